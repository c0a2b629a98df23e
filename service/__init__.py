"""REST front of the hazard service (FastAPI). Queues tasks by name; never imports numerics."""
