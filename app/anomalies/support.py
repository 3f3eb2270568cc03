"""How a layer's features rest on the rows trips stored: the anomalies on detections, the
roughness's stretches on observations. A trip's rows are replaced as a whole (processed
again) or taken out (deleted): the features they fed are recomputed from the rows left,
and one left with none is deleted."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sqlalchemy import delete, select
from sqlalchemy.orm import Session


@dataclass(frozen=True)
class Support:
    """A layer's ``feature`` model resting on its ``row`` model, whose column ``feature_id``
    names the feature and ``trip_id`` the trip; ``refresh`` recomputes a feature from its
    rows."""

    feature: type
    row: type
    feature_id: str
    refresh: Callable[[Session, object], bool]

    def rows_of(self, session: Session, feature_id: int) -> Sequence:
        return session.scalars(select(self.row).where(
            getattr(self.row, self.feature_id) == feature_id)).all()

    def visible(self, session: Session, feature_id: int, *, min_devices: int | None,
                device_id: str | None):
        """The feature when its reader may see it (else None): seen by at least
        ``min_devices`` devices (None: any), or fed by a row of device ``device_id``."""
        feature = session.get(self.feature, feature_id)
        if feature is None:
            return None
        if min_devices is None or feature.devices >= min_devices:
            return feature
        if device_id is not None and session.scalar(select(self.row.id).where(
                getattr(self.row, self.feature_id) == feature_id,
                self.row.device_id == device_id).limit(1)) is not None:
            return feature
        return None

    def rows_of_trip(self, session: Session, trip_id: str) -> Sequence:
        return session.scalars(select(self.row).where(self.row.trip_id == trip_id)).all()

    def remove_trip(self, session: Session, trip_id: str) -> set[int]:
        """Take a trip's rows out of the features they fed (each recomputed from the rows
        left); returns the features touched. Those left with none are kept until
        :meth:`drop_empty`, so that a trip processed again finds its own features (the same
        ids) again."""
        old = self.rows_of_trip(session, trip_id)
        if not old:
            return set()
        touched = {getattr(r, self.feature_id) for r in old}
        session.execute(delete(self.row).where(self.row.trip_id == trip_id))
        session.flush()
        for feature_id in sorted(touched):
            feature = session.get(self.feature, feature_id)
            if feature is not None and self.rows_of(session, feature_id):
                self.refresh(session, feature)
        session.flush()
        return touched

    def drop_empty(self, session: Session, feature_ids: set[int]) -> None:
        """Delete the features among ``feature_ids`` that no row supports any more."""
        for feature_id in sorted(feature_ids):
            feature = session.get(self.feature, feature_id)
            if feature is not None and not self.rows_of(session, feature_id):
                session.delete(feature)
        session.flush()
