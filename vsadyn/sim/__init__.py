"""vsadyn.sim: the simulator of the two-link DVSA arm and the paper's data protocol.

- `config`: every assumed number of the simulated arm (`DEFAULT_CONFIG`, scenario files);
- `arm`: the nominal and the "true" `vsadyn.ArmModel` (`nominal_arm`, `true_arm`);
- `simulator`: the batched closed-loop integrator (`Scenario`, `simulate`, `integrate`);
- `integrator`: the RK4 step every simulation here takes (`rk4_step`);
- `compiled`: the compiled plant (right-hand side, RK4, sensors and PID of a batch of recordings);
- `sensors`, `controller`, `contact`, `motion`: encoders, torque report and noise; the
  gain-scheduled PID (`pid_torque`, one control period); the operator's collisions;
  point-to-point and Fourier references;
- `body`, `reactions`, `impact`: the second contact model (a link hitting an ISO/TS 15066 body
  region), the safety reactions after an alarm, and the impact simulator with the detector and
  the reaction in the loop (`ImpactSimulator`, `sample_impacts`);
- `protocol`: the paper's splits written as a dataset (`generate_dataset`), in one world or in a
  calibration and an operation world;
- `effects`: the unmodelled effects (`EFFECTS`, `with_effects`) and the two sessions of a world
  (`load_worlds`, `operation_world`);
- `routines`: the static payload routine (`payload_routine`), each pose approached from both sides;
- ``python -m vsadyn.generate`` and ``python -m vsadyn.bench``: the commands.

The libraries (`observers`, `identification`, `learned`) never import this
package: what they need of the simulated arm, the caller passes.
"""

from .arm import builtin_urdf_path, nominal_arm, true_arm
from .config import (DEFAULT_CONFIG, EFFECTS, config_hash, default_config, full_config, load_scenario, load_worlds,
                     merge_config, operation_world, with_effects)
from .body import ISO_TS_15066, BodyRegion, body_region
from .contact import Collision, switch_label
from .motion import Reference, fourier_reference
from .protocol import PROTOCOLS, generate_dataset, protocol_scenarios
from .impact import ImpactSimulator, sample_impacts, safety_config
from .reactions import REACTIONS, parse_reaction
from .simulator import Scenario, integrate, simulate
from .routines import PAYLOAD_POSES, payload_routine, static_routine_reference

__all__ = [
    "DEFAULT_CONFIG",
    "default_config",
    "full_config",
    "merge_config",
    "load_scenario",
    "config_hash",
    "builtin_urdf_path",
    "nominal_arm",
    "true_arm",
    "EFFECTS",
    "with_effects",
    "operation_world",
    "load_worlds",
    "Collision",
    "switch_label",
    "ISO_TS_15066",
    "BodyRegion",
    "body_region",
    "ImpactSimulator",
    "sample_impacts",
    "safety_config",
    "REACTIONS",
    "parse_reaction",
    "Reference",
    "fourier_reference",
    "Scenario",
    "simulate",
    "integrate",
    "PROTOCOLS",
    "generate_dataset",
    "protocol_scenarios",
    "PAYLOAD_POSES",
    "payload_routine",
    "static_routine_reference",
]
