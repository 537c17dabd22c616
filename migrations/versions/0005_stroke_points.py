"""each stroke's number of points, for the per-view and per-participant caps

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-16 17:10:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('strokes', schema=None) as batch_op:
        batch_op.add_column(sa.Column('n_points', sa.Integer(), nullable=False,
                                      server_default='0'))
    # Strokes stored before count with their real size (SQLite's JSON1 and PostgreSQL both
    # have json_array_length).
    op.execute("UPDATE strokes SET n_points = json_array_length(points)")


def downgrade() -> None:
    with op.batch_alter_table('strokes', schema=None) as batch_op:
        batch_op.drop_column('n_points')
