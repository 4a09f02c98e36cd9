"""lapgrasp: computed-torque control of a robotic laparoscopic grasper.

The main flow reads as a sentence::

    robot = lapgrasp.load_robot("section5_two_link")
    controller = lapgrasp.ComputedTorqueIntegral(robot, lapgrasp.Gains.of(2, kp=12, kd=21, ki=5))
    result = lapgrasp.simulate(robot, controller, lapgrasp.paper_reference(),
                               lapgrasp.ConstantDisturbance([1.0, 0.5]), duration=30.0, dt=1e-3)
    result.plot()

or, from a scenario file: ``lapgrasp.load_scenario("paper-fig8").run()``.
"""

from ._version import __version__ as __version__  # re-exported
from .analysis import ErrorDynamics
from .controllers import (
    AdaptiveComputedTorque,
    ComputedTorque,
    ComputedTorqueFilteredPID,
    ComputedTorqueIntegral,
    ComputedTorqueObserver,
    ComputedTorqueTorqueIntegral,
    Gains,
    TaskSpaceComputedTorque,
    observer_estimate,
)
from .description import Description, find_description, render_xacro
from .disturbances import (
    ConstantDisturbance,
    FunctionDisturbance,
    NoDisturbance,
    PhysiologicalTremor,
    Sensor,
    StepDisturbance,
    ToolForce,
    ToolTremor,
)
from .exceptions import (
    AdaptationRateWarning,
    CacheWarning,
    CodegenMismatch,
    CompareError,
    ControllerError,
    DescriptionError,
    DescriptionNotFound,
    DisturbanceError,
    FrameNotFound,
    IdentificationError,
    JointNotFound,
    LapgraspError,
    LapgraspWarning,
    LimitExceeded,
    LoopError,
    MissingExtra,
    ModelError,
    NameNotFound,
    OutputError,
    PlanError,
    ReferenceFallbackWarning,
    ReferenceSpecError,
    ScenarioError,
    SimulationDiverged,
    SimulationError,
    StudyError,
    TremorError,
    TrocarError,
    TuneError,
    UnstableGainsWarning,
    UnsupportedJoint,
    UntrustedCache,
    UntrustedDescriptionWarning,
    ViewerError,
)
from .model import JointInfo, Robot, load_robot
from .parameters import BaseParameters, Payload
from .plan import TaskPath, suturing_path
from .references import (
    Chirp,
    Constant,
    Fourier,
    MinimumJerk,
    Sampled,
    Sinusoid,
    TremorReference,
    ViaPoints,
    paper_reference,
)
from .results import RunInfo, SimulationResult
from .scenarios import Scenario, Setup, load_scenario
from .simulation import simulate
from .tremor import TremorSignal
from .tuning import tune

__all__ = [
    "AdaptiveComputedTorque",
    "BaseParameters",
    "Fourier",
    "IdentificationError",
    "Payload",
    "ComputedTorque",
    "ComputedTorqueFilteredPID",
    "ComputedTorqueIntegral",
    "ComputedTorqueObserver",
    "ComputedTorqueTorqueIntegral",
    "Constant",
    "ConstantDisturbance",
    "ControllerError",
    "ErrorDynamics",
    "FunctionDisturbance",
    "Gains",
    "MinimumJerk",
    "NoDisturbance",
    "PhysiologicalTremor",
    "Scenario",
    "Setup",
    "ScenarioError",
    "Sensor",
    "SimulationDiverged",
    "SimulationError",
    "RunInfo",
    "SimulationResult",
    "Sinusoid",
    "StepDisturbance",
    "ToolForce",
    "ToolTremor",
    "TremorReference",
    "TremorSignal",
    "ViaPoints",
    "load_scenario",
    "observer_estimate",
    "paper_reference",
    "simulate",
    "tune",
    "Description",
    "DescriptionError",
    "DescriptionNotFound",
    "FrameNotFound",
    "JointInfo",
    "JointNotFound",
    "LapgraspError",
    "LoopError",
    "ModelError",
    "NameNotFound",
    "Robot",
    "find_description",
    "load_robot",
    "render_xacro",
    "AdaptationRateWarning",
    "CacheWarning",
    "CodegenMismatch",
    "CompareError",
    "DisturbanceError",
    "LapgraspWarning",
    "LimitExceeded",
    "OutputError",
    "ReferenceFallbackWarning",
    "ReferenceSpecError",
    "StudyError",
    "TremorError",
    "TuneError",
    "UnstableGainsWarning",
    "UnsupportedJoint",
    "UntrustedCache",
    "UntrustedDescriptionWarning",
    "ViewerError",
    "MissingExtra",
    "Chirp",
    "PlanError",
    "Sampled",
    "TaskPath",
    "TaskSpaceComputedTorque",
    "TrocarError",
    "suturing_path",
]
