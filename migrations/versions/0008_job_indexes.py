"""indexes that answer the per-user quota and the outbox's dispatch without reading job rows

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-17 06:00:00.000000
"""

from alembic import op

revision = '0008'
down_revision = '0007'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_index('ix_jobs_owner_status', 'jobs', ['owner_id', 'status'], unique=False)
    op.create_index('ix_jobs_outbox', 'jobs', ['status', 'dispatch_pending', 'owner_id', 'not_before', 'created_at'],
                    unique=False)


def downgrade() -> None:
    op.drop_index('ix_jobs_outbox', table_name='jobs')
    op.drop_index('ix_jobs_owner_status', table_name='jobs')
