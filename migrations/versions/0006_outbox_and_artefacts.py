"""the job outbox (dispatch_pending, dispatched_at) and artefacts stored apart from
results: a report job's PDF and HTML move out of its result row

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-16 17:40:00.000000
"""

import base64
import json

import sqlalchemy as sa
from alembic import op

revision = '0006'
down_revision = '0005'
branch_labels = None
depends_on = None

MEDIA_TYPES = {"pdf": "application/pdf", "html": "text/html; charset=utf-8"}
UPDATE_BY_ID = sa.text("UPDATE results SET data = :data WHERE id = :id").bindparams(sa.bindparam("data", type_=sa.JSON))
UPDATE_BY_JOB = sa.text("UPDATE results SET data = :data WHERE job_id = :job").bindparams(
    sa.bindparam("data", type_=sa.JSON))


def upgrade() -> None:
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('dispatch_pending', sa.Boolean(), nullable=False, server_default=sa.false()))
        batch_op.add_column(sa.Column('dispatched_at', sa.DateTime(timezone=True), nullable=True))
        batch_op.create_index(batch_op.f('ix_jobs_dispatch_pending'), ['dispatch_pending'], unique=False)
    # a queued job may never have reached the queue (the fault this revision mends): send
    # every one again; a second message for a job already on the queue is harmless
    op.execute("UPDATE jobs SET dispatch_pending = true WHERE status = 'queued'")
    op.create_table('artefacts',
                    sa.Column('id', sa.Integer(), nullable=False),
                    sa.Column('job_id', sa.String(length=32), nullable=False),
                    sa.Column('name', sa.String(length=64), nullable=False),
                    sa.Column('media_type', sa.String(length=64), nullable=False),
                    sa.Column('content', sa.LargeBinary(), nullable=False),
                    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
                    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], ondelete='CASCADE'),
                    sa.PrimaryKeyConstraint('id'),
                    sa.UniqueConstraint('job_id', 'name'))
    connection = op.get_bind()
    results = connection.execute(sa.text(
        "SELECT results.id, results.job_id, results.data, results.created_at FROM results "
        "JOIN jobs ON jobs.id = results.job_id WHERE jobs.kind = 'report'")).all()
    for result_id, job_id, data, created in results:
        data = json.loads(data) if isinstance(data, str) else data
        files = data.get("files") or {}
        for name, encoded in files.items():
            connection.execute(sa.text("INSERT INTO artefacts (job_id, name, media_type, content, created_at) "
                                       "VALUES (:job, :name, :media, :content, :created)"),
                               {"job": job_id, "name": name, "media": MEDIA_TYPES[name],
                                "content": base64.b64decode(encoded), "created": created})
        data["files"] = sorted(files)
        connection.execute(UPDATE_BY_ID, {"data": data, "id": result_id})


def downgrade() -> None:
    connection = op.get_bind()
    rows = connection.execute(sa.text("SELECT job_id, name, content FROM artefacts")).all()
    files: dict[str, dict[str, str]] = {}
    for job_id, name, content in rows:
        files.setdefault(job_id, {})[name] = base64.b64encode(content).decode()
    for job_id, named in files.items():
        data = connection.execute(sa.text("SELECT data FROM results WHERE job_id = :job"), {"job": job_id}).scalar()
        data = json.loads(data) if isinstance(data, str) else data
        data["files"] = named
        connection.execute(UPDATE_BY_JOB, {"data": data, "job": job_id})
    op.drop_table('artefacts')
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_jobs_dispatch_pending'))
        batch_op.drop_column('dispatched_at')
        batch_op.drop_column('dispatch_pending')
