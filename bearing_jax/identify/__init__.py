"""Defect-size identification: fit width and extra clearance d_r to a recording's features,
by Levenberg-Marquardt (or Adam) through the differentiable simulator (see `fit`)."""

from .features import FITTED_FAULTS as FITTED_FAULTS
from .features import Features as Features
from .features import FeatureSpec as FeatureSpec
from .features import features as features
from .fit import identify as identify
from .fit import linearised_estimate as linearised_estimate
from .fit_model import FIT_MODELS as FIT_MODELS
from .fit_model import FitModel as FitModel
from .fit_model import choose_fit_model as choose_fit_model
from .interval import EntryExitInterval as EntryExitInterval
from .interval import entry_exit_interval as entry_exit_interval
from .loss import LossWeights as LossWeights
from .loss import expected_features as expected_features
from .loss import residuals as residuals
from .many import JointIdentification as JointIdentification
from .many import identify_many as identify_many
from .methods import AbstractFitMethod as AbstractFitMethod
from .methods import Adam as Adam
from .methods import LevenbergMarquardt as LevenbergMarquardt
from .options import IdentifyOptions as IdentifyOptions
from .parameters import Bounds as Bounds
from .parameters import DefectEstimate as DefectEstimate
from .result import Identification as Identification
from .transfer_path import TransferPath as TransferPath
from .transfer_path import TransferPathFit as TransferPathFit
from .uncertainty import BootstrapStd as BootstrapStd
from .uncertainty import LaplaceStd as LaplaceStd
from .uncertainty import ProfileStd as ProfileStd
