"""Model room: the paper's spring-network energy, its solvers and the virtual experiments.

Pure numpy (scipy only where a method or a snap needs it). What the model needs of a design
comes through :func:`params_from_design`; geometry is never imported.
"""

from .params import ModelParams, params_from_design
from .predict import Prediction, predict
from .solve import METHODS, solve

__all__ = ["METHODS", "ModelParams", "Prediction", "params_from_design", "predict", "solve"]
