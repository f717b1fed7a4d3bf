"""The package's version, in a module of its own so that the layers above the engine can read it
without importing `jaxtalk` itself, whose `say` reaches back up into the renderer."""

__version__ = "0.1.0"
