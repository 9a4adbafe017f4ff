"""Recognition across expressions (thesis 5.1): identity features of shapes under the
combined or the bilinear model, distances between probes and a gallery, ranks, CMC
curves and the leave-one-out evaluation of tables 5.1 and 5.2.
"""

from .identification import (NORMS, evaluate, identification_from_distances, identify,
                             leave_one_out, model_features, pairwise_distances)

__all__ = ["NORMS", "evaluate", "identification_from_distances", "identify", "leave_one_out",
           "model_features", "pairwise_distances"]
