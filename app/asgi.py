"""The ASGI entry point for uvicorn workers: `app.asgi:app` (settings from the environment)."""

from app.main import create_app

app = create_app()
