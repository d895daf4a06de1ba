"""Alembic, configured in code: the migrations ship in the package (``resources.MIGRATIONS``,
the project's ``migrations/`` in a checkout)."""

from __future__ import annotations

from alembic import command
from alembic.config import Config

from ..config import settings
from ..resources import MIGRATIONS


def alembic_config(url: str | None = None) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.set_main_option("sqlalchemy.url", (url or settings().database_url).replace("%", "%%"))
    return config


def upgrade(url: str | None = None) -> None:
    command.upgrade(alembic_config(url), "head")
