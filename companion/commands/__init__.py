"""Sub-commands of the ``companion`` command line; each module has ``add_arguments`` and ``run``."""
