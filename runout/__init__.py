"""The top of the project: the ``runout`` command (``runout/cli.py``)."""
