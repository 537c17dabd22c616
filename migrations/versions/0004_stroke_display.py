"""the video's size on the participant's screen, per stroke

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 03:10:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Nullable: strokes stored before were converted to video pixels without keeping the
    # size they were drawn at, and nothing can recover it.
    with op.batch_alter_table('strokes', schema=None) as batch_op:
        batch_op.add_column(sa.Column('display_w', sa.Float(), nullable=True))
        batch_op.add_column(sa.Column('display_h', sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('strokes', schema=None) as batch_op:
        batch_op.drop_column('display_h')
        batch_op.drop_column('display_w')
