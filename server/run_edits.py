"""Corrections of a run's tracks, as a reviewer makes them before the tracks become labels: merge a track
into another (an ID switch undone), split one from a frame on (two objects on one id), delete a track or
some of its frames (a false track), set its class. Each edit is one transaction; the run's metrics, which
no longer hold, are dropped, and its config keeps the list of edits made. A copy of the run, made first,
keeps the tracker's own output beside the corrected one."""

from __future__ import annotations

from sqlalchemy import delete, func, insert, literal, select, update
from sqlalchemy.orm import Session

from server.api.schemas_runs import ClassEdit, DeleteEdit, MergeEdit, SplitEdit
from server.db.models import TrackBox, TrackRun


def copy_run(session: Session, run: TrackRun) -> TrackRun:
    """A new run with the run's boxes, to correct while the original stays as the tracker left it: the same
    clip, model and source, no job (its job's outputs are not the copy's), no metrics, `config.copied_from`."""
    copy = TrackRun(team_id=run.team_id, clip_id=run.clip_id, model_version_id=run.model_version_id, source=run.source,
                    config={**(run.config or {}), "copied_from": run.id})
    session.add(copy)
    session.flush()
    columns = [c.name for c in TrackBox.__table__.columns if c.name not in ("id", "run_id")]
    session.execute(insert(TrackBox).from_select(["run_id", *columns], select(
        literal(copy.id), *(getattr(TrackBox, c) for c in columns)).where(TrackBox.run_id == run.id)))
    return copy


class EditRefused(Exception):
    """An edit that cannot apply (`status` is the HTTP status that says why, `field` the edit's field at
    fault); nothing was changed."""

    def __init__(self, status: int, message: str, field: str = "track_id"):
        super().__init__(message)
        self.status, self.field = status, field


def _frames(session: Session, run_id: int, track_id: int) -> list[int]:
    return list(session.scalars(select(TrackBox.frame).where(TrackBox.run_id == run_id, TrackBox.track_id == track_id)
                                .order_by(TrackBox.frame)))


def apply_edit(session: Session, run: TrackRun, edit: MergeEdit | SplitEdit | DeleteEdit | ClassEdit) -> dict:
    """Apply one edit to the run's boxes (the caller commits): {"boxes": how many changed, "track_id": the
    track that holds them now (a split's new one; null after a delete)}."""
    frames = _frames(session, run.id, edit.track_id)
    if not frames:
        raise EditRefused(404, f"run {run.id} has no track {edit.track_id}")
    of_track = (TrackBox.run_id == run.id) & (TrackBox.track_id == edit.track_id)
    holder: int | None = edit.track_id
    if isinstance(edit, MergeEdit):
        if edit.into == edit.track_id:
            raise EditRefused(422, "a track cannot merge into itself", "into")
        clash = sorted(set(frames) & set(_frames(session, run.id, edit.into)))
        if clash:
            raise EditRefused(409, f"tracks {edit.track_id} and {edit.into} both have a box in frame(s) "
                              f"{', '.join(map(str, clash[:10]))}{' ...' if len(clash) > 10 else ''}: delete one of "
                              "each pair first (one object has one box a frame)", "into")
        changed = session.execute(update(TrackBox).where(of_track).values(track_id=edit.into)).rowcount
        holder = edit.into
    elif isinstance(edit, SplitEdit):
        if not frames[0] < edit.from_frame <= frames[-1]:
            raise EditRefused(422, f"track {edit.track_id} spans frames {frames[0]}-{frames[-1]}: split it from a frame "
                              f"after its first and up to its last", "from_frame")
        holder = (session.scalar(select(func.max(TrackBox.track_id)).where(TrackBox.run_id == run.id)) or 0) + 1
        changed = session.execute(update(TrackBox).where(of_track, TrackBox.frame >= edit.from_frame)
                                  .values(track_id=holder)).rowcount
    elif isinstance(edit, DeleteEdit):
        first = frames[0] if edit.frame_from is None else edit.frame_from
        last = frames[-1] if edit.frame_to is None else edit.frame_to
        if last < first:
            raise EditRefused(422, f"frame_to ({last}) is before frame_from ({first})", "frame_to")
        changed = session.execute(delete(TrackBox).where(of_track, TrackBox.frame >= first, TrackBox.frame <= last)).rowcount
        if not changed:
            raise EditRefused(422, f"track {edit.track_id} has no box in frames {first}-{last} (it spans "
                              f"{frames[0]}-{frames[-1]})", "frame_from")
        holder = edit.track_id if _frames(session, run.id, edit.track_id) else None
    else:
        changed = session.execute(update(TrackBox).where(of_track).values(cls=edit.cls)).rowcount
    run.metrics = None
    run.config = {**(run.config or {}), "edits": [*(run.config or {}).get("edits", []), edit.model_dump()]}
    return {"boxes": changed, "track_id": holder}
