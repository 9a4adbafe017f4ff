"""Geometry of meshes and images (thesis 3.3, 4.2.1, 4.7, A.1): mesh checks, stray
(non-finite or importer-made origin) vertices, normals and edges, Laplacians, rasterising,
landmark alignment, the cylindrical projection, closest points on a surface (exact
distances, nearest vertices, located points) and the distance heatmap. Everything here
knows only vertices, faces and pixels; no face model and no registration state.
"""

from .alignment import LandmarkError, Similarity, align_landmarks, fit_rigid, landmark_positions
from .closest_points import (NearestVertex, SurfaceDistance, SurfaceIndex, closest_points,
                             locate_on_surface, point_surface_distance)
from .cylindrical import ProjectionError, cylinder_frame, project
from .heatmap import heatmap_colors
from .laplacian import edge_lengths, mesh_laplacian
from .mesh import MeshError, check_faces, check_vertices, median_edge_length, triangulate, vertex_normals
from .raster import interpolate, rasterize
from .stray_vertices import stray_vertex_mask, without_vertices

__all__ = ["LandmarkError", "MeshError", "NearestVertex", "ProjectionError", "Similarity",
           "SurfaceDistance", "SurfaceIndex", "align_landmarks", "check_faces", "check_vertices",
           "closest_points", "cylinder_frame", "edge_lengths", "fit_rigid", "heatmap_colors",
           "interpolate", "landmark_positions", "locate_on_surface", "median_edge_length",
           "mesh_laplacian", "point_surface_distance", "project", "rasterize", "stray_vertex_mask",
           "triangulate", "vertex_normals", "without_vertices"]
