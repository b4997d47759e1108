"""The package version, in a module of its own so that code which stamps it (provenance, model files,
simulator READMEs) imports it without importing the package's ``__init__`` and what that pulls in."""

__version__ = "0.1.0"
