"""The Boussinesq solver: batched states, operators, time stepping, diagnostics. Knows nothing of RL."""

from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import DDCConfig, FlowConfig, RBCConfig, ScalarSpec, SchemeConfig, WallCondition
from sb3_convection.physics.diagnostics import (
    kinetic_energy,
    local_nusselt,
    max_divergence,
    nusselt,
    nusselt_bottom,
    nusselt_depth,
    nusselt_top,
    nusselt_volume,
    roll_count,
    scalar_variance,
    variance_half_lives,
    sherwood_dissipation,
    sherwood_midplane,
    sherwood_volume,
)
from sb3_convection.physics.initial_conditions import two_layer_salinity
from sb3_convection.physics.grid import cell_centres_x, cell_centres_y, face_positions_x, face_positions_y
from sb3_convection.physics.solver import BoussinesqSolver
from sb3_convection.physics.state import FlowState, SimulationDiverged

__all__ = [
    "BoussinesqSolver",
    "DDCConfig",
    "FlowConfig",
    "FlowState",
    "RBCConfig",
    "ScalarSpec",
    "SchemeConfig",
    "SimulationDiverged",
    "WallCondition",
    "cell_centres_x",
    "cell_centres_y",
    "face_positions_x",
    "face_positions_y",
    "kinetic_energy",
    "load_baseline",
    "local_nusselt",
    "max_divergence",
    "nusselt",
    "nusselt_bottom",
    "nusselt_depth",
    "nusselt_top",
    "nusselt_volume",
    "roll_count",
    "scalar_variance",
    "sherwood_dissipation",
    "sherwood_midplane",
    "sherwood_volume",
    "two_layer_salinity",
    "variance_half_lives",
]
