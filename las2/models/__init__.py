"""The LAS2 networks and their building blocks.

Importing any ``las2.models`` module registers the built-in models: each model module ends with its
:class:`~las2.models.records.ModelRecord`, and this file imports those modules (a new architecture adds its
module here, one line).
"""

from las2.models import las2, las2_h  # noqa: F401  (register the built-in models)
