# `make docs` builds this site into site/. docs/hooks.py adds the pages and figures generated
# from the code at build time (the scenario and CLI references, the studies' figures);
# mkdocstrings renders the docstrings of the models and conventions pages.
site_name: aidnav
site_description: Gravity-aware aided inertial navigation
repo_name: aidnav
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false   # page.html, not page/: links work from file:// without a server

theme:
  name: material
  font: false            # no Google Fonts: the site works offline
  features:
    - navigation.sections
    - content.code.copy

extra_css:
  - stylesheets/extra.css

# maths typeset offline: MathJax is copied into site/mathjax/ by docs/hooks.py (no CDN)
extra_javascript:
  - javascripts/mathjax-config.js
  - mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            members: false
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            heading_level: 3

hooks:
  - docs/hooks.py
exclude_docs: |
  hooks.py

nav:
  - Home: index.md
  - Install: install.md
  - Quick start: quickstart.md
  - Trajectories: trajectories.md
  - Your own data: your-own-data.md
  - Using aidnav from Python: python.md
  - Conventions: reference/conventions.md
  - Scenario reference: reference/scenario.md
  - Models: reference/models.md
  - Aiding measurements: aids.md
  - Studies:
      - The 1979 report: studies/grafarend-1979.md
      - The EKF on the cruise scenarios: studies/ekf-cruise.md
      - Smoothing and fix outages: studies/smoothing-and-outages.md
      - Gradiometer class: studies/gradiometer-class.md
  - Scaling: scaling.md
  - CLI reference: reference/cli.md
  - Design notes: design.md

markdown_extensions:
  - tables
  - def_list
  - attr_list
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.snippets:
      check_paths: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
