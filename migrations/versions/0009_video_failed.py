"""views passed over because their video could not be shown

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-24 19:10:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0009'
down_revision = '0008'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('session_items', schema=None) as batch_op:
        batch_op.add_column(sa.Column('video_failed', sa.String(length=16), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('session_items', schema=None) as batch_op:
        batch_op.drop_column('video_failed')
