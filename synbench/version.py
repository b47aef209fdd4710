"""synbench's version, in a module of its own so that library modules (io's provenance) read it
without importing the package root, which imports them."""
__version__ = "0.1.0"
