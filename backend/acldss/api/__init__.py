"""The REST API (FastAPI): thin routers over the engine's schemas and the job layer."""
