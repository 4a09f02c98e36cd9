"""What a run records, declared once: the record's fields in order, each with its size.

:func:`record_layout` gives each field's columns for a run's sizes; the compiled loop is built with the
offsets as constants (``R_<FIELD>``, :meth:`lapgrasp.loop.options.Variant.constants`), and a single run's
result and a batch's trajectories read the same slices: no offset arithmetic is written anywhere else.
"""

from __future__ import annotations

#: The recorded fields per sample, in order, and each one's size: ``"n"`` (one per joint), ``"nz"`` (the
#: law's state), ``"nx"`` (the plant components' state) or a number; the last two only for a task-space law
#: (its measured task).
RECORD = (
    ("q", "n"),          # position [rad]
    ("v", "n"),          # velocity [rad/s]
    ("a", "n"),          # acceleration [rad/s^2]
    ("u", "n"),          # the applied command [N m]
    ("z", "nz"),         # the law's state (a sampled controller: the one that produced the held command)
    ("x", "nx"),         # the plant components' state (lapgrasp.plant), slot by slot
    ("d", "n"),          # the joint torque of the disturbance the plant felt [N m]
    ("q_ref", "n"),      # the reference [rad]
    ("v_ref", "n"),      # its velocity [rad/s]
    ("a_ref", "n"),      # its acceleration [rad/s^2]
    ("u_ff", "n"),       # the torque of exact tracking on the controller's model [N m] (the feedback energy's)
    ("tip", 3),          # a task-space law's tip, measured on the plant [m]
    ("rcm_error", 1),    # and its RCM error [m]
)
#: The fields only a task-space law records.
TASK_FIELDS = ("tip", "rcm_error")


def record_layout(n: int, nz: int, *, task: bool, nx: int = 0) -> dict[str, slice]:
    """Each recorded field's columns for a run of ``n`` joints, a law state of ``nz`` and a plant state of ``nx``.

    Args:
        n: The number of joints.
        nz: The size of the law's state.
        task: The law is a task-space one (its tip and RCM error are recorded too).
        nx: The size of the plant components' state.
    """
    sizes = {"n": n, "nz": nz, "nx": nx}
    out: dict[str, slice] = {}
    at = 0
    for name, size in RECORD:
        if name in TASK_FIELDS and not task:
            continue
        width = sizes[size] if isinstance(size, str) else size
        out[name] = slice(at, at + width)
        at += width
    return out


def record_width(n: int, nz: int, *, task: bool, nx: int = 0) -> int:
    """The number of recorded columns (:func:`record_layout`'s last stop).

    Args:
        n: The number of joints.
        nz: The size of the law's state.
        task: The law is a task-space one.
        nx: The size of the plant components' state.
    """
    return max((s.stop for s in record_layout(n, nz, task=task, nx=nx).values()), default=0)


def offsets(n: int, nz: int, *, task: bool, nx: int = 0) -> dict[str, int]:
    """The first column of every field, as the loop's constants ``R_<FIELD>`` (a task-space field: 0 without).

    Args:
        n: The number of joints.
        nz: The size of the law's state.
        task: The law is a task-space one.
        nx: The size of the plant components' state.
    """
    lay = record_layout(n, nz, task=task, nx=nx)
    return {f"R_{name.upper()}": lay[name].start if name in lay else 0 for name, _ in RECORD}
