"""Celery workers of the hazard service: the thin glue between the job store and the engine.

Importing this package (or ``worker.app``) imports neither the engine nor any numerics;
``worker.execute`` and ``worker.aggregate`` load them inside the functions that run jobs.
"""
