"""an admin's forced password change (users.must_change_password), and the audit log read
by user (ix_audit_log_user_id: the admin's audit page filters on it)

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-19 09:00:00.000000
"""

import sqlalchemy as sa
from acldss.db.models import guard_downgrade
from alembic import op

revision = '0011'
down_revision = '0010'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('users', schema=None) as batch_op:
        batch_op.add_column(sa.Column('must_change_password', sa.Boolean(), server_default=sa.false(),
                                      nullable=False))
    op.create_index(op.f('ix_audit_log_user_id'), 'audit_log', ['user_id'], unique=False)


def downgrade() -> None:
    """Refused while a user must change their password: the column's loss would let them
    log in with the password an admin no longer trusts."""
    guard_downgrade(op.get_bind(), revision, {"users.must_change_password (forced password changes)":
                                              "SELECT count(*) FROM users WHERE must_change_password"})
    op.drop_index(op.f('ix_audit_log_user_id'), table_name='audit_log')
    with op.batch_alter_table('users', schema=None) as batch_op:
        batch_op.drop_column('must_change_password')
