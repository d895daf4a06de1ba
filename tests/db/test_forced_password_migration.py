"""Migration 0011 on SQLite and PostgreSQL: the forced password change's column and the
audit log's user index match the models, and a downgrade that would forget a forced change
refuses, saying so, unless told it may."""

import argparse

import pytest
from acldss.db.migrate import alembic_config, upgrade
from acldss.db.models import Base, DataLoss
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from service import empty_database
from sqlalchemy import create_engine, text


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_a_forced_change_is_not_forgotten_by_a_downgrade(backend, tmp_path):
    url = empty_database(backend, tmp_path)
    upgrade(url)
    engine = create_engine(url)
    with engine.begin() as connection:
        assert compare_metadata(MigrationContext.configure(connection), Base.metadata) == []
        connection.execute(text("INSERT INTO users (username, password_hash, role, created_at) "
                                "VALUES ('dr-1', 'x', 'clinician', '2026-01-01 09:00:00')"))
        assert not connection.scalar(text("SELECT must_change_password FROM users"))  # the default
        connection.execute(text("UPDATE users SET must_change_password = true"))
    with pytest.raises(DataLoss, match=r"users.must_change_password .*: 1 rows"):
        command.downgrade(alembic_config(url), "0010")
    with engine.connect() as connection:
        assert connection.scalar(text("SELECT must_change_password FROM users"))
    forced = alembic_config(url)
    forced.cmd_opts = argparse.Namespace(x=["allow_data_loss=1"])
    command.downgrade(forced, "0010")
    with engine.connect() as connection:
        assert connection.scalar(text("SELECT version_num FROM alembic_version")) == "0010"
        assert connection.scalar(text("SELECT username FROM users")) == "dr-1"
    upgrade(url)
    with engine.connect() as connection:
        assert not connection.scalar(text("SELECT must_change_password FROM users"))
    engine.dispose()
