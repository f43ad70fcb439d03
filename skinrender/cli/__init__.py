"""The ``skinrender`` command line: one module per command group, shared option definitions, no library code."""
