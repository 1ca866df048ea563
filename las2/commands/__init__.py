"""Sub-commands of the ``las2`` CLI.

Each module here defines ``NAME`` (the sub-command), ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Modules import torch and the models inside ``run`` so that ``las2 --help`` stays fast.
"""
