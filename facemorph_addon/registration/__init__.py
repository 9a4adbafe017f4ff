"""Registration of a face scan to the reference (thesis chapter 4): landmark files and
the required landmarks, the pipeline (alignment, model fit, optical-flow correspondence,
adaptive-smoothness energy, the final pull onto the scan surface), its quality measures,
the debug pictures and bootstrapping, which grows the model from registered scans.
"""

from .bootstrapping import Scan, bootstrapped_model, other_persons_model, register_sequence
from .landmarks import LandmarkFileError, read_landmarks, write_landmarks
from .pipeline import (Reference, RegistrationCancelled, RegistrationError, RegistrationOptions,
                       RegistrationResult, prepare, register)

__all__ = ["LandmarkFileError", "Reference", "RegistrationCancelled", "RegistrationError",
           "RegistrationOptions", "RegistrationResult", "Scan", "bootstrapped_model",
           "other_persons_model", "prepare", "read_landmarks", "register", "register_sequence",
           "write_landmarks"]
