"""Wheel-slip controllers of Oniz, Kayacan, Kaynak 2009 (PID, GPID, SMC, GSMC), the GM(1,1) gray
predictor and the reference slip: plain Python, what the controller FMUs run.

See :mod:`controllers.base` for the evaluate/commit interface shared by all four controllers.
"""
from .base import INPUTS, OUTPUTS, Controller
from .gray import GrayPredictor, gm11_fit, gm11_predict, positive_shift
from .parameters import (CONTROLLER_PARAMETERS, GPID_PARAMETERS, GSMC_PARAMETERS, PID_PARAMETERS,
                         REFERENCE_PARAMETERS, SMC_PARAMETERS)
from .pid import PID, GrayPID
from .reference import Reference
from .smc import SMC, GraySMC, NominalModel
from .switch import LowSpeedSwitch

__all__ = ["INPUTS", "OUTPUTS", "Controller", "GrayPredictor", "gm11_fit", "gm11_predict", "positive_shift",
           "CONTROLLER_PARAMETERS",
           "GPID_PARAMETERS", "GSMC_PARAMETERS", "PID_PARAMETERS", "REFERENCE_PARAMETERS", "SMC_PARAMETERS",
           "PID", "GrayPID", "Reference", "SMC", "GraySMC", "NominalModel", "LowSpeedSwitch"]
