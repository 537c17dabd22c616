"""participants screened out by the study's device requirements

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-17 22:40:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0006'
down_revision = '0005'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'screen_outs',
        sa.Column('id', sa.Integer(), nullable=False),
        sa.Column('study_id', sa.Integer(), nullable=False),
        sa.Column('reason', sa.String(length=32), nullable=False),
        sa.Column('at', sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('id'),
    )
    with op.batch_alter_table('screen_outs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_screen_outs_study_id'), ['study_id'], unique=False)


def downgrade() -> None:
    with op.batch_alter_table('screen_outs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_screen_outs_study_id'))
    op.drop_table('screen_outs')
