"""Blender data to arrays and back: the adapters the operators and commands share.

Meshes and mesh files (``foreach_get`` / ``foreach_set`` only, files through Blender's
importers and exporters), landmark empties and reference heads, objects' person and expression labels, the model head and the
scene's cached model and a model packed into the .blend, scan images and registered textures, a registration's stored
figures, headless preview renders and scene housekeeping. Each module converts; none
holds an algorithm (that is ``facemorph_addon``) or a Blender class.
"""

__all__ = ["landmark_objects", "mesh_data", "mesh_files", "model_cache", "model_head", "model_texture",
           "object_labels", "packed_model", "reference", "render", "result_info", "scan_source", "scene",
           "texture_data"]
