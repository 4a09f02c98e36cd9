"""Computed-torque (inverse-dynamics) controllers: one file per law, found by :mod:`.registry`.

Each law cancels the model's dynamics, ``u = M(q) a_ref + C(q, v) v + g(q)``
(one RNEA call), with the tracking error ``e = q_d - q``: PD (the paper's eq. 13,
``pd.py``), integral action in acceleration space (eq. 7-8, ``integral.py``) or
in torque space (``torque_integral.py``), a momentum observer (``observer.py``),
Slotine-Li adaptation (``adaptive.py``), a filtered-derivative PID
(``pid_filtered.py``) and resolved acceleration in task space
(``task_space.py``). A law's file holds its class and its arithmetic;
:mod:`.base` holds what they share.
"""

from __future__ import annotations

from .adaptive import AdaptiveComputedTorque
from .base import MODEL_KEYS, Controller, GainLike, Gains
from .integral import ComputedTorqueIntegral
from .observer import ComputedTorqueObserver, observer_estimate
from .pd import ComputedTorque
from .pid_filtered import ComputedTorqueFilteredPID
from .registry import CONTROLLERS, LAW_FILES
from .task_space import TaskSpaceComputedTorque
from .torque_integral import ComputedTorqueTorqueIntegral

__all__ = [
    "CONTROLLERS",
    "LAW_FILES",
    "MODEL_KEYS",
    "AdaptiveComputedTorque",
    "ComputedTorque",
    "ComputedTorqueIntegral",
    "ComputedTorqueFilteredPID",
    "ComputedTorqueObserver",
    "ComputedTorqueTorqueIntegral",
    "Controller",
    "GainLike",
    "Gains",
    "TaskSpaceComputedTorque",
    "observer_estimate",
]
