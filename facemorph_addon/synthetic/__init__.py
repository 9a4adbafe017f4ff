"""Synthetic data: a procedural reference head, a parametric identity and
expression model on it, and a virtual range scanner (numpy and scipy only).

All lengths are millimetres unless a result says otherwise (a
:class:`~facemorph_addon.synthetic.scanner.VirtualScan` reports its units).
"""
