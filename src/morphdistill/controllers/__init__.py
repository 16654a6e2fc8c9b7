"""Controllers: Global FC, Modular FC, Global Tx as torch modules, flat-parameter views, and a
batched numpy forward for Global FC. torch is imported only when a model is built."""

from morphdistill.controllers.io import ControllerFileError, load_controller, save_controller
from morphdistill.controllers.numpy_fc import global_fc_forward
from morphdistill.controllers.params import (
    UnknownControllerError,
    get_flat,
    init_params,
    make_model,
    n_params,
    set_flat,
    unique_rows,
)
from morphdistill.names import CONTROLLER_KINDS as KINDS

__all__ = [
    "KINDS",
    "ControllerFileError",
    "UnknownControllerError",
    "get_flat",
    "global_fc_forward",
    "init_params",
    "load_controller",
    "make_model",
    "n_params",
    "save_controller",
    "set_flat",
    "unique_rows",
]
