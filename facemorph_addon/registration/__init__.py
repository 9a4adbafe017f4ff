"""Registration of a face scan to the reference (thesis chapter 4): the options and their
knob table, landmark and reference files, the pipeline (alignment, model fit,
optical-flow correspondence, adaptive-smoothness energy, the final pull onto the scan
surface), its quality measures, the debug pictures, bootstrapping (which grows the model
from registered scans) and the batch driver with its resumable results folder, which
every job that registers scans goes through.
"""

from .batch import BatchResult, BatchScan, ScanData, ScanOutcome, register_batch
from .bootstrapping import bootstrapped_model, neutral_first, other_persons_model
from .cancellation import RegistrationCancelled
from .landmarks import REQUIRED_LANDMARKS, LandmarkFileError, missing_required, read_landmarks, write_landmarks
from .options import KNOBS, RegistrationOptions, check_options, options_from_knobs
from .pipeline import Reference, RegistrationError, RegistrationResult, prepare, register
from .reference_file import ReferenceFile, read_reference_file
from .results_folder import ResultsFolder, ResultsFolderError, output_names

__all__ = ["KNOBS", "REQUIRED_LANDMARKS", "BatchResult", "BatchScan", "LandmarkFileError", "Reference",
           "ReferenceFile", "RegistrationCancelled", "RegistrationError", "RegistrationOptions",
           "RegistrationResult", "ResultsFolder", "ResultsFolderError", "ScanData", "ScanOutcome",
           "bootstrapped_model", "check_options", "missing_required", "neutral_first", "options_from_knobs",
           "other_persons_model", "output_names", "prepare", "read_landmarks", "read_reference_file",
           "register", "register_batch", "write_landmarks"]
