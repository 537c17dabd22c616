"""the video's first request, its playback's start and replays per view, strokes' clock checks, simulated and
duplicate-ID participants

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-24 14:30:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0008'
down_revision = '0007'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('session_items', schema=None) as batch_op:
        batch_op.add_column(sa.Column('video_at', sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column('playing_at', sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column('replays', sa.Integer(), server_default='0',
                                      nullable=False))
    with op.batch_alter_table('strokes', schema=None) as batch_op:
        batch_op.add_column(sa.Column('clock', sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column('server_lag_s', sa.Float(), nullable=True))
    with op.batch_alter_table('participants', schema=None) as batch_op:
        batch_op.add_column(sa.Column('simulated', sa.Boolean(), server_default=sa.false(),
                                      nullable=False))
        batch_op.add_column(sa.Column('duplicate_id', sa.Boolean(), server_default=sa.false(),
                                      nullable=False))
        batch_op.add_column(sa.Column('ended', sa.String(length=16), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('participants', schema=None) as batch_op:
        batch_op.drop_column('ended')
        batch_op.drop_column('duplicate_id')
        batch_op.drop_column('simulated')
    with op.batch_alter_table('strokes', schema=None) as batch_op:
        batch_op.drop_column('server_lag_s')
        batch_op.drop_column('clock')
    with op.batch_alter_table('session_items', schema=None) as batch_op:
        batch_op.drop_column('replays')
        batch_op.drop_column('playing_at')
        batch_op.drop_column('video_at')
