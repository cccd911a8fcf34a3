"""The version of lsbench, in a module of its own: a leaf every layer may read."""

__version__ = "0.1.0"
