"""Reproductions of published studies with aidnav.

Modules
-------
grafarend1979
    The 1979 report's Simulation I, quantization analysis and Simulation II, each in the report's
    own procedure and corrected, plus the same questions asked of aidnav's pipeline; the back end
    of ``aidnav studies grafarend1979`` (:func:`grafarend1979.studies_grafarend1979_command`).
"""
