"""Sensors: ideal outputs from truth and error models."""
