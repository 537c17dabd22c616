"""scenarios and running times of clips, too-fast views, enrolment attempts, hashed participant tokens

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14 21:00:00
"""
import hashlib

import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('study_clips', schema=None) as batch_op:
        batch_op.add_column(sa.Column('scenario', sa.String(length=64), server_default='',
                                      nullable=False))
        batch_op.add_column(sa.Column('video_s', sa.Float(), server_default='0', nullable=False))
    # Clips of studies created before: their running time as the motion plus a second of
    # holds (the renderer's default holds are 0.5 s before and after), so every reader
    # takes `video_s` as it is.
    op.execute("UPDATE study_clips SET video_s = motion_start_s + duration_s + 1.0")
    # Their scenes were not recorded: each clip counts as a scene of its own, so their
    # blocks are planned as before (a scene may then come back under another method).
    op.execute("UPDATE study_clips SET scenario = 'legacy:' || clip_id")
    with op.batch_alter_table('session_items', schema=None) as batch_op:
        batch_op.add_column(sa.Column('too_fast', sa.Boolean(), server_default=sa.false(),
                                      nullable=False))
    op.create_table('enrolment_attempts',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('client', sa.String(length=64), nullable=False),
    sa.Column('at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('enrolment_attempts', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_enrolment_attempts_at'), ['at'], unique=False)
        batch_op.create_index(batch_op.f('ix_enrolment_attempts_client'), ['client'], unique=False)

    # Participant tokens: keep only their SHA-256. Existing cookies keep working (their hash
    # is what is stored now); such participants have no salt, so a new browser cannot be
    # given their cookie again.
    with op.batch_alter_table('participants', schema=None) as batch_op:
        batch_op.add_column(sa.Column('token_hash', sa.String(length=64), nullable=True))
        batch_op.add_column(sa.Column('token_salt', sa.String(length=64), nullable=True))
    conn = op.get_bind()
    participants = sa.table('participants', sa.column('id', sa.Integer),
                            sa.column('token', sa.String), sa.column('token_hash', sa.String))
    for pid, raw in conn.execute(sa.select(participants.c.id, participants.c.token)).all():
        conn.execute(participants.update().where(participants.c.id == pid).values(
            token_hash=hashlib.sha256(raw.encode()).hexdigest()))
    with op.batch_alter_table('participants', schema=None) as batch_op:
        batch_op.alter_column('token_hash', existing_type=sa.String(length=64), nullable=False)
        batch_op.create_unique_constraint('uq_participants_token_hash', ['token_hash'])
        batch_op.drop_column('token')


def downgrade() -> None:
    # The clear tokens are gone: a downgrade gives every participant a new (unusable) one.
    with op.batch_alter_table('participants', schema=None) as batch_op:
        batch_op.add_column(sa.Column('token', sa.String(length=64), nullable=True))
    conn = op.get_bind()
    conn.execute(sa.text("UPDATE participants SET token = token_hash"))
    with op.batch_alter_table('participants', schema=None) as batch_op:
        batch_op.alter_column('token', existing_type=sa.String(length=64), nullable=False)
        batch_op.drop_constraint('uq_participants_token_hash', type_='unique')
        batch_op.drop_column('token_salt')
        batch_op.drop_column('token_hash')
        batch_op.create_unique_constraint('uq_participants_token', ['token'])
    with op.batch_alter_table('enrolment_attempts', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_enrolment_attempts_client'))
        batch_op.drop_index(batch_op.f('ix_enrolment_attempts_at'))
    op.drop_table('enrolment_attempts')
    with op.batch_alter_table('session_items', schema=None) as batch_op:
        batch_op.drop_column('too_fast')
    with op.batch_alter_table('study_clips', schema=None) as batch_op:
        batch_op.drop_column('video_s')
        batch_op.drop_column('scenario')
