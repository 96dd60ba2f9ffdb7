"""Defect-size identification: fit width and extra clearance d_r to a recording's features,
by Levenberg-Marquardt (or Adam) through the differentiable simulator (see `fit`)."""

from .features import Features as Features
from .features import FeatureSpec as FeatureSpec
from .features import features as features
from .fit import Identification as Identification
from .fit import IdentifyOptions as IdentifyOptions
from .fit import identify as identify
from .fit import linearised_estimate as linearised_estimate
from .interval import EntryExitInterval as EntryExitInterval
from .interval import entry_exit_interval as entry_exit_interval
from .loss import LossWeights as LossWeights
from .loss import expected_features as expected_features
from .loss import residuals as residuals
from .parameters import Bounds as Bounds
from .parameters import DefectEstimate as DefectEstimate
