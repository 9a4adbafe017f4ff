"""Reference heads in Blender: landmarks as vertex indices, regions as vertex groups."""

from . import landmark_objects, mesh_data

REFERENCE_PROPERTY = "facemorph_reference"
UNITS_PROPERTY = "facemorph_units"
PRIOR_PROPERTY = "facemorph_prior"
"""The model file of the prior transferred onto a reference (Transfer Prior, the ICT preset)."""


def mark_reference(obj, landmark_indices, regions, units):
    """Make ``obj`` a reference: store its landmarks, regions (vertex groups) and units."""
    landmark_objects.set_reference_landmarks(obj, landmark_indices)
    for name, indices in regions.items():
        group = obj.vertex_groups.get(name) or obj.vertex_groups.new(name=name)
        group.add([int(i) for i in indices], 1.0, "REPLACE")
    obj[REFERENCE_PROPERTY] = True
    obj[UNITS_PROPERTY] = units


def import_reference(path, name, info, collection=None):
    """Import a reference head file and mark it with ``info`` (a samples ``Reference``)."""
    obj = mesh_data.import_mesh_file(path)
    obj.name = name
    obj.data.name = name
    if collection is not None:
        for owner in list(obj.users_collection):
            owner.objects.unlink(obj)
        collection.objects.link(obj)
    mark_reference(obj, info.landmarks, info.regions, info.units)
    return obj


def reference_units(obj):
    """The units a reference object was marked with (mm when it has none)."""
    return str(obj.get(UNITS_PROPERTY, "mm"))


def is_reference(obj):
    return obj is not None and obj.type == "MESH" and bool(obj.get(REFERENCE_PROPERTY))



def set_reference_prior(obj, stored_path):
    """Remember ``stored_path`` (as :func:`~.model_cache.stored_path` gives it) as ``obj``'s prior."""
    obj[PRIOR_PROPERTY] = str(stored_path)


def reference_prior(obj):
    """The prior transferred onto a reference object: its model file's path, or None."""
    return obj.get(PRIOR_PROPERTY) if obj is not None else None
