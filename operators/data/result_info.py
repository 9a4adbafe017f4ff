"""What a registration tells the artist: its figures in the reference's unit (mm for the
samples) with the scan's own unit named, the scan's repaired problems, which mesh was
registered and the heatmap's legend. Kept on the result object for the Registration panel.
"""

import math

import numpy as np

INFO_PROPERTY = "facemorph_report"
UNIT_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
UNIT_TOLERANCE = 1.6
"""Faces differ in size: a landmark-fit scale within this factor of a unit's names that unit."""


def scan_unit(scale, reference_units):
    """The scan's length unit, named from the landmark fit's ``scale`` (scan to reference units).

    Returns e.g. ``"m"`` for a metre scan registered onto a mm reference, else
    ``"1 scan unit = 38.2 mm"`` when no common unit is near.
    """
    if reference_units in UNIT_MM:
        unit_mm = scale * UNIT_MM[reference_units]
        for name, size in UNIT_MM.items():
            if abs(math.log(unit_mm / size)) < math.log(UNIT_TOLERANCE):
                return name
    return f"1 scan unit = {scale:.3g} {reference_units}"


def registration_info(result, heatmap_limit, reference_units, source):
    """The figures of one registration, all lengths in ``reference_units``.

    Parameters
    ----------
    result : RegistrationResult
    heatmap_limit : float
        Distance shown as full red, in scan units.
    reference_units : str
    source : str
        Which mesh of the scan was registered (evaluated or base mesh).
    """
    scale = float(result.alignment.transform.scale)
    with_data = ~result.no_data
    median = float(np.median(result.distance[with_data])) * scale if with_data.any() else float("nan")
    return {"median_distance": median, "landmark_rms": float(result.alignment.rms),
            "no_data_percent": 100.0 * float(result.no_data.mean()), "units": reference_units,
            "scan_units": scan_unit(scale, reference_units), "heatmap_limit": float(heatmap_limit) * scale,
            "source": source, "warnings": "\n".join(result.warnings), "prior": result.prior.text()}


def summary_line(info, seconds):
    """One report line of :func:`registration_info`, with the run time."""
    units = info["units"]
    warnings = info["warnings"].replace("\n", "; ")
    return (f"{seconds:.1f} s, median distance to the scan {info['median_distance']:.3g} {units}, "
            f"landmark RMS {info['landmark_rms']:.3g} {units}, {info['no_data_percent']:.0f}% of vertices "
            f"without data; scan in {info['scan_units']}, its {info['source']} registered; {info['prior']}"
            + (f"; warnings: {warnings}" if warnings else ""))


def store_info(obj, info):
    """Keep :func:`registration_info` on the result object (for the panel)."""
    obj[INFO_PROPERTY] = info


def stored_info(obj):
    """The figures kept on a result object, or None for other objects."""
    stored = obj.get(INFO_PROPERTY) if obj is not None else None
    return None if stored is None else stored.to_dict()


def draw_info(layout, obj):
    """The active result's figures, warnings and heatmap legend, in the Registration panel."""
    info = stored_info(obj)
    if info is None:
        return
    units = info["units"]
    box = layout.box()
    box.label(text=f"'{obj.name}'")
    column = box.column(align=True)
    column.label(text=f"Median distance to the scan: {info['median_distance']:.3g} {units}")
    column.label(text=f"Landmark RMS: {info['landmark_rms']:.3g} {units}")
    column.label(text=f"No scan data: {info['no_data_percent']:.0f}% of vertices")
    column.label(text=f"Scan in {info['scan_units']}; its {info['source']}")
    for part in info.get("prior", "").split("; "):
        column.label(text=part)
    for warning in filter(None, info["warnings"].split("\n")):
        column.label(text=warning, icon="ERROR")
    legend = box.column(align=True)
    legend.label(text="Heatmap: distance to the scan", icon="COLOR")
    legend.label(text=f"blue 0 {units}  ...  red {info['heatmap_limit']:.2g} {units} or more")
    legend.label(text="grey: no scan data (filled from the model)")
    legend.operator("facemorph.show_heatmap")
