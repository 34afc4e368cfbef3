"""Every robot body at once: their state read, and their velocities written, in one `pymunk.batch` call each.

One Python call per body costs about a microsecond of attribute wrappers; at n = 1000 and 10 sub-steps a tick
that was the largest part of the physics phase (tools/bench/pymunk_batch.py). pymunk.batch walks the space's
bodies in Chipmunk's own order, not World's: `BodyTable` finds that order from the bodies' ids and takes and
gives rows in World's order (body k is row k).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pymunk
import pymunk.batch as batch

Fields = batch.BodyFields
_STATE = Fields.POSITION | Fields.ANGLE | Fields.VELOCITY | Fields.ANGULAR_VELOCITY
_DRIVE = Fields.VELOCITY | Fields.ANGULAR_VELOCITY


def _columns(layout: batch.Layout, fields: Sequence[Fields]) -> list[int]:
    """The element of a pymunk.batch record that holds each component of `fields`, in order."""
    return [layout[field][0] + c for field in fields for c in range(layout[field][1])]


# The columns of `BodyTable.read()`, which are pymunk.batch's own (so a read is one copy, not a gather).
_READ_LAYOUT = batch.get_body_layout(_STATE)
X, Y, ANGLE, VX, VY, OMEGA = _columns(
    _READ_LAYOUT, (Fields.POSITION, Fields.ANGLE, Fields.VELOCITY, Fields.ANGULAR_VELOCITY)
)
VELOCITY = slice(VX, OMEGA + 1)  # the columns `write_velocities` takes, in order
_WRITE_COLUMNS = _columns(batch.get_body_layout(_DRIVE), (Fields.VELOCITY, Fields.ANGULAR_VELOCITY))
if _WRITE_COLUMNS != [0, 1, 2] or (VY - VX, OMEGA - VX) != (1, 2):  # pymunk.batch is marked experimental
    raise ImportError(
        f"fallin.world.bodies: pymunk {pymunk.version} packs batch records in an order it does not expect"
    )


class BodyTable:
    """The state of `bodies` (every body in `space`, which holds no others) as one (n, 6) array."""

    def __init__(self, space: pymunk.Space, bodies: Sequence[pymunk.Body]) -> None:
        self._space = space
        self._bodies = tuple(bodies)
        n = len(self._bodies)
        self._stride = _READ_LAYOUT.float_stride
        self._read_buffer = batch.Buffer()
        # Exported to pymunk once and refilled in place: a Buffer keeps the storage it was given.
        self._records = np.zeros((n, 3))
        self._write_buffer = batch.Buffer()
        self._write_buffer.set_float_buf(self._records)
        self._native: np.ndarray | None = None
        self.reorder()

    def reorder(self) -> None:
        """Learn the order pymunk.batch walks the bodies in. Chipmunk keeps it while no body is added or removed
        (dynamic and kinematic bodies share one array); World calls this again whenever a body changes type."""
        ids = batch.Buffer()
        batch.get_space_bodies(self._space, Fields.BODY_ID, ids)
        native_ids = memoryview(ids.int_buf()).cast("P").tolist()
        row = {body.id: k for k, body in enumerate(self._bodies)}
        if sorted(native_ids) != sorted(row):
            raise RuntimeError(f"BodyTable: the space holds {len(native_ids)} bodies, not the table's {len(row)}")
        native = np.array([row[i] for i in native_ids], dtype=np.intp)  # native record j is World's row native[j]
        self._native = None if np.array_equal(native, np.arange(len(native))) else native

    def read(self) -> np.ndarray:
        """A new (n, 6) array of every body's pose and velocity (columns X, Y, ANGLE, VX, VY, OMEGA), row k for
        body k."""
        buffer = self._read_buffer
        buffer.clear()
        batch.get_space_bodies(self._space, _STATE, buffer)
        records = np.frombuffer(buffer.float_buf(), dtype=np.float64).reshape(-1, self._stride)
        if self._native is None:
            return records.copy()  # pymunk reuses the buffer's memory
        ordered = np.empty_like(records)
        ordered[self._native] = records
        return ordered

    def write_velocities(self, velocities: np.ndarray) -> None:
        """Set every body's velocity and angular velocity from `velocities`, (n, 3): vx, vy, omega by row."""
        self._records[...] = velocities if self._native is None else velocities[self._native]
        batch.set_space_bodies(self._space, _DRIVE, self._write_buffer)
