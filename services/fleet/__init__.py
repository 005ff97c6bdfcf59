"""The fleet API: one place to watch and drive every cell on the bus (FastAPI)."""
