"""5x5 voxel bodies: validity, descriptors, sampling, mutation, paths, the paper's named bodies.

Pure numpy; knows nothing of simulation. A body is a (5, 5) int8 array, row 0 on top, materials
0 empty, 1 rigid, 2 soft, 3 horizontal actuator, 4 vertical actuator.
"""

from morphdistill.bodies.grid import (
    ACTIVE_MATERIALS,
    EMPTY,
    H_ACT,
    N_MATERIALS,
    RIGID,
    SHAPE,
    SOFT,
    V_ACT,
    InvalidBodyError,
    as_body,
    body_key,
    descriptors,
    format_body,
    is_connected,
    is_valid,
    largest_component,
    n_active,
    n_voxels,
    parse_body,
    shift_bottom_left,
    validate,
)
from morphdistill.bodies.named import NAMED_BODIES, named_body, resolve_body
from morphdistill.bodies.paths import body_path, hamming, transition
from morphdistill.bodies.sampling import MIN_ACTUATORS, mutate_body, mutated_sample, random_body

__all__ = [
    "ACTIVE_MATERIALS",
    "EMPTY",
    "H_ACT",
    "MIN_ACTUATORS",
    "NAMED_BODIES",
    "N_MATERIALS",
    "RIGID",
    "SHAPE",
    "SOFT",
    "V_ACT",
    "InvalidBodyError",
    "as_body",
    "body_key",
    "body_path",
    "descriptors",
    "format_body",
    "hamming",
    "is_connected",
    "is_valid",
    "largest_component",
    "mutate_body",
    "mutated_sample",
    "n_active",
    "n_voxels",
    "named_body",
    "parse_body",
    "random_body",
    "resolve_body",
    "shift_bottom_left",
    "transition",
    "validate",
]
