"""Statistical face models (thesis chapter 2, 5.1): PPCA, the expression model and the
combined identity-plus-expression model with its inference, the reduced and the bilinear
models, fitting coefficients to shapes, the versioned model file, models built from
examples or imported from ICT-FaceKit, the standard (ARKit, FACS) names of expressions,
and the model quality measures.
"""

from .bilinear import BilinearModel, fit_bilinear, infer_bilinear, select_identity_modes
from .coefficients import ModelFit, fit_coefficients, model_face
from .example_sets import NEUTRAL, label_from_name, model_from_labelled
from .expression import combined_infer, expression_free, fit_expression_model, transfer_expression
from .expression_names import ARKIT_BLENDSHAPES, BASIC_EXPRESSION_UNITS, standard_name
from .ict import load_ict_facekit
from .model_file import FaceModel, ModelFileError, check_topology, load_model, save_model
from .ppca import PPCAModel, fit_ppca, infer, ppca_from_components, reconstruct, sample
from .quality import compactness, generalization, specificity
from .reduced import fit_reduced_ppca
from .shape_import import model_from_examples, model_from_ict, model_from_modes

__all__ = ["ARKIT_BLENDSHAPES", "BASIC_EXPRESSION_UNITS", "BilinearModel", "FaceModel", "ModelFileError",
           "ModelFit", "NEUTRAL", "PPCAModel", "check_topology", "combined_infer", "compactness", "expression_free",
           "fit_bilinear", "fit_coefficients", "fit_expression_model", "fit_ppca",
           "fit_reduced_ppca", "generalization", "infer", "infer_bilinear", "label_from_name",
           "load_ict_facekit", "load_model", "model_face", "model_from_examples",
           "model_from_ict", "model_from_labelled", "model_from_modes", "ppca_from_components",
           "reconstruct", "sample", "save_model", "select_identity_modes", "specificity",
           "standard_name", "transfer_expression"]
