"""vecomp HTTP service (FastAPI)."""
