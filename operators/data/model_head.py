"""The model head: a face model as a mesh whose shape keys are the model's sliders.

Basis is the identity mean. Key ``id_00`` ... holds the first, second ... column of
``C_id`` (its value is that identity coefficient), ``xp_mean`` the expression mean
``mean_xp`` (1 when an expression is applied, 0 for the expression-free face),
``xp_00`` ... the columns of ``C_xp``, and one key per labelled expression (its mean
displacement, e.g. ``smile``). Slider range is +-3 standard deviations, widened when a
fitted coefficient lies beyond.
"""

import numpy as np

from . import landmark_objects, mesh_data, model_cache, packed_model

MODEL_PATH_PROPERTY = "facemorph_model"
IDENTITY_PREFIX = "id_"
EXPRESSION_PREFIX = "xp_"
EXPRESSION_MEAN_KEY = "xp_mean"
SLIDER_RANGE = 3.0


def key_names(prefix, count):
    """``["id_00", "id_01", ...]``: zero-padded to the width of the largest index."""
    width = max(2, len(str(count - 1)))
    return [f"{prefix}{index:0{width}d}" for index in range(count)]


def add_delta_keys(obj, base, names, deltas):
    """One shape key per displacement (n, 3) in ``deltas``, at value 0."""
    for name, delta in zip(names, deltas):
        key = mesh_data.add_shape_key(obj, name, base + delta, value=0.0)
        key.slider_min, key.slider_max = -SLIDER_RANGE, SLIDER_RANGE


def columns(model_part):
    """The columns of a PPCA model's ``C`` as (k, n, 3) displacements."""
    return model_part.components.T.reshape(model_part.n_components, -1, 3)


def create_model_head(model, model_path, name="model_head", collection=None):
    """A new model-head object for ``model`` (the file at ``model_path``)."""
    base = model.identity.mean.reshape(-1, 3)
    obj = mesh_data.new_object(name, mesh_data.new_mesh(name, base, model.faces, model.uv, model.uv_faces),
                               collection)
    obj.shape_key_add(name="Basis", from_mix=False)
    add_delta_keys(obj, base, key_names(IDENTITY_PREFIX, model.identity.n_components), columns(model.identity))
    if model.expression is not None:
        mean_key = mesh_data.add_shape_key(obj, EXPRESSION_MEAN_KEY, base + model.expression.mean.reshape(-1, 3),
                                           value=0.0)
        mean_key.slider_min, mean_key.slider_max = 0.0, 1.0
        add_delta_keys(obj, base, key_names(EXPRESSION_PREFIX, model.expression.n_components),
                       columns(model.expression))
    named = model.named_expressions
    add_delta_keys(obj, base, list(named), [delta.reshape(-1, 3) for delta in named.values()])
    landmark_objects.set_reference_landmarks(obj, model.landmarks)
    for region, mask in model.region_masks.items():
        obj.vertex_groups.new(name=region).add(np.flatnonzero(mask).tolist(), 1.0, "REPLACE")
    obj[MODEL_PATH_PROPERTY] = str(model_path)
    return obj


def is_model_head(obj):
    return obj is not None and obj.type == "MESH" and MODEL_PATH_PROPERTY in obj


def head_model(obj):
    """The FaceModel behind a model head: its packed model (:mod:`.packed_model`), else its file."""
    return model_cache.load_cached(packed_model.packed_model_path(obj) or obj[MODEL_PATH_PROPERTY])


def prefixed_keys(obj, prefix):
    """The shape keys ``<prefix>00``, ``<prefix>01`` ... of ``obj``, in index order."""
    blocks = obj.data.shape_keys.key_blocks if obj.data.shape_keys else []
    keys = [key for key in blocks if key.name.startswith(prefix) and key.name[len(prefix):].isdigit()]
    return sorted(keys, key=lambda key: int(key.name[len(prefix):]))


def coefficients(obj, prefix):
    """Current slider values of the ``prefix`` keys, shape (k,)."""
    return np.array([key.value for key in prefixed_keys(obj, prefix)])


def set_coefficients(obj, prefix, values):
    """Set the ``prefix`` sliders to ``values`` (k,), widening a slider's range if needed."""
    keys = prefixed_keys(obj, prefix)
    if len(keys) != len(values):
        raise ValueError(f"'{obj.name}' has {len(keys)} '{prefix}' sliders, got {len(values)} values")
    for key, value in zip(keys, np.asarray(values, dtype=float)):
        key.slider_min = min(-SLIDER_RANGE, np.floor(value))
        key.slider_max = max(SLIDER_RANGE, np.ceil(value))
        key.value = float(value)


def set_key_value(obj, name, value):
    """Set shape key ``name`` to ``value`` if the object has it."""
    blocks = obj.data.shape_keys.key_blocks if obj.data.shape_keys else {}
    if name in blocks:
        blocks[name].value = value


def named_expression_keys(obj, model):
    """The shape keys of the model's labelled expressions."""
    blocks = obj.data.shape_keys.key_blocks
    return [blocks[name] for name in model.named_expressions if name in blocks]


def clear_expression(obj, model):
    """All expression sliders to zero: the expression-free face (thesis fig. 5.3)."""
    set_coefficients(obj, EXPRESSION_PREFIX, np.zeros(len(prefixed_keys(obj, EXPRESSION_PREFIX))))
    set_key_value(obj, EXPRESSION_MEAN_KEY, 0.0)
    for key in named_expression_keys(obj, model):
        key.value = 0.0


def apply_fit(obj, fit):
    """Set the sliders from a :class:`~facemorph_addon.models.coefficients.ModelFit`."""
    model = head_model(obj)
    clear_expression(obj, model)
    set_coefficients(obj, IDENTITY_PREFIX, fit.identity)
    if fit.expression is not None:
        set_coefficients(obj, EXPRESSION_PREFIX, fit.expression)
        set_key_value(obj, EXPRESSION_MEAN_KEY, 1.0)

