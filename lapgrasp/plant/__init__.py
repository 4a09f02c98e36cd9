"""The plant, made of components: the rigid body's joints (:mod:`~lapgrasp.plant.rigid`) and what a run adds.

Each component is one file here (its class and its ``force``/``rate`` arithmetic), found by
:mod:`~lapgrasp.plant.registry` and handed to the closed loop.
"""

from __future__ import annotations

from .base import Component, plant_parameters, plant_slots, plant_state, plant_state_names
from .registry import COMPONENT_FILES
from .rigid import RigidBody
from .tissue import Tissue
from .transmission import Transmission

__all__ = ["COMPONENT_FILES", "Component", "RigidBody", "Tissue", "Transmission", "plant_parameters", "plant_slots",
           "plant_state", "plant_state_names"]
