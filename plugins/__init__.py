"""Built-in approximators of lsbench, each registered through the public ``lsbench`` hook."""
