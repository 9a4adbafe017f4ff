"""The registration's options and the table of its user-facing knobs (thesis appendix B.4.2).

:class:`RegistrationOptions` holds every option of
:func:`~facemorph_addon.registration.pipeline.register`. :data:`KNOBS` lists the ones a
user sets (name, type, default, range, help text, thesis section): the scene properties,
the Registration panel and the ``register`` command line's options are made from it, and
:func:`check_options` checks every value against its range before any work starts. To
add a knob, add its field to :class:`RegistrationOptions` and its row to :data:`KNOBS`.
"""

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

from ..geometry.cylindrical import DEFAULT_PIXELS_PER_EDGE
from ..texture.warp import DEFAULT_TEXTURE_SIZE
from .correspondence import FlowOptions
from .energy import EnergyOptions
from .model_fit import FitOptions
from .surface_fit import SurfaceFitOptions


@dataclass(frozen=True)
class RegistrationOptions:
    """Options of :func:`register` (the thesis's tool options, appendix B.4.2, and more).

    Attributes
    ----------
    energy : EnergyOptions
        Adaptive data weights of the energy (thesis 4.5.2: ``fsm_low``, ``wsmooth``, ...).
    norm_cos : float
        Exclude scan areas seen at a grazing angle (cosine below this); 0 disables.
    no_rec : bool
        Skip the model fit: the reference itself is the approximation.
    use_expression : bool
        Fit the model's expression components too.
    expression_sigma : float
        Prior standard deviation of the expression coefficients, in the model's own
        standard deviations (:mod:`.expression_prior`): 1 is the model as built, smaller
        binds the fit closer to the neutral face, 0 fits the identity part only.
    expression_min_gain : float
        The expression fallback: the identity part alone is fit too, and the registration
        goes on with it when the expression part explains less than this share of what
        the identity part leaves of the scan's surface and less than
        ``expression_min_landmark_gain`` of its distances to the placed landmarks
        (:func:`~.expression_prior.overruled`: the scan's expression is outside the
        model); 0 never falls back.
    expression_min_landmark_gain : float
        The fallback's share of the landmark distances (landmarks the user placed or read
        from a file; detected ones are not evidence, :func:`~.pipeline.register`'s
        ``detected_landmarks``).
    iterations : int
        Correspondence / energy rounds.
    color_rounds : int
        Further rounds when the flow matches colours (scan colours and a
        texture model), each from the current result with ``refine_flow``:
        colour still tells where a vertex belongs on the surface once the
        result has the scan's shape (normals alone then match everywhere).
        The second round takes the benchmark's 95th percentile from 2.90 to
        2.82 mm (10 scans) for about 1.2 s; a third gains 0.01 mm.
    refine_flow : FlowOptions
        Flow of those rounds (small remaining displacements: few levels).
    refit_model : bool
        In each round, refit the model coefficients and anisotropic scale to
        the flow's correspondences, then to the energy's result where the
        scan has data (point-to-point), solving the energy again relative to
        each better approximation, which fills the vertices without data
        (outlook 4.7.1).
    fill_with_expression : bool
        After each round, the vertices without scan data are filled again,
        guided by the identity part of the model refit to the result (the
        person's neutral face, chapter 3), and the vertices with data are
        kept with weight ``fill_weight``. True guides the fill with the
        expression model too, which suits one learnt from complete shapes;
        one bootstrapped from registrations knows its examples' unseen parts
        only as their own fills (see the README's registration results).
    fill_weight : float
        Data weight of that last fill for the vertices with scan data.
    resolution : float
        Image pixels per reference edge length.
    fit : FitOptions
    flow : FlowOptions
    surface : SurfaceFitOptions
        ``surface.iterations = 0`` disables the final pull.
    max_landmark_error : float
        Largest RMS landmark residual of the alignment, as a fraction of the
        landmarks' RMS spread, before the scan is refused as not matching.
    landmark_surface_tolerance : float
        Largest landmark distance from the scan surface, same unit.
    min_coverage : float
        Least fraction of the face region with data.
    max_fit_residual : float
        Largest 90th-percentile residual of the model fit, in spacings.
    max_correction_mad : float
        Correspondences moving a vertex farther from the approximation than
        the median plus this many robust standard deviations of all such
        corrections are dropped (flow outliers); 0 keeps them all.
    max_median_distance : float
        Largest median distance from the result to the scan, in spacings.
    debug : bool
        Keep intermediate images in the result.
    """

    energy: EnergyOptions = EnergyOptions()
    norm_cos: float = 0.0
    no_rec: bool = False
    use_expression: bool = True
    expression_sigma: float = 1.0
    expression_min_gain: float = 0.4
    expression_min_landmark_gain: float = 0.5
    iterations: int = 1
    color_rounds: int = 2
    refine_flow: FlowOptions = FlowOptions(levels=2, iterations=1)
    refit_model: bool = True
    fill_with_expression: bool = False
    fill_weight: float = 1.0
    resolution: float = DEFAULT_PIXELS_PER_EDGE
    fit: FitOptions = FitOptions()
    flow: FlowOptions = FlowOptions()
    surface: SurfaceFitOptions = SurfaceFitOptions()
    max_landmark_error: float = 0.3
    landmark_surface_tolerance: float = 0.15
    min_coverage: float = 0.25
    max_fit_residual: float = 4.0
    max_correction_mad: float = 2.0
    max_median_distance: float = 1.0
    debug: bool = False


@dataclass(frozen=True)
class Knob:
    """One user-facing option.

    Attributes
    ----------
    name : str
        The scene property's name and the parsed argument's (the command-line
        option is ``flag``).
    kind : type
        ``float``, ``int`` or ``bool``.
    default : float, int or bool
    low, high : float or None
        Inclusive range (None: unbounded on that side; numbers must be finite).
    label : str
        The panel's label.
    help : str
        One sentence for the tooltip and ``--help``.
    section : str
        The thesis section that defines it.
    flag : str
        The command-line option.
    field : str
        Its field of :class:`RegistrationOptions`, dotted for a nested one
        (``"energy.wsmooth"``); empty for ``texture_size``, which is the batch's.
    metavar : str
        What the command-line option's value is, for ``--help`` (``SHARE``); empty for a bool.
    """

    name: str
    kind: type
    default: object
    low: float = None
    high: float = None
    label: str = ""
    help: str = ""
    section: str = ""
    flag: str = ""
    field: str = ""
    metavar: str = ""

    def value_in(self, options):
        """The knob's value in ``options`` (a :class:`RegistrationOptions`)."""
        value = options
        for part in self.field.split("."):
            value = getattr(value, part)
        return value

    def check(self, value):
        """``value`` converted to :attr:`kind`; ValueError naming :attr:`flag` if out of range."""
        if self.kind is bool:
            if not isinstance(value, (bool, int)) or value not in (0, 1):
                raise ValueError(f"{self.flag} must be true or false, got {value!r}")
            return bool(value)
        number = _number(value, self.kind, self.flag)
        if (self.low is not None and number < self.low) or (self.high is not None and number > self.high):
            raise ValueError(f"{self.flag} must be {self.range_text()}, got {value!r}")
        return number

    def range_text(self):
        """The range in words, e.g. 'between 0 and 1'."""
        kind = "a whole number" if self.kind is int else "a finite number"
        if self.low is not None and self.high is not None:
            return f"{kind} between {self.low:g} and {self.high:g}"
        if self.low is not None:
            return f"{kind} of at least {self.low:g}"
        return kind if self.high is None else f"{kind} of at most {self.high:g}"


def _number(value, kind, flag):
    """``value`` as a finite ``kind``; ValueError naming ``flag`` otherwise."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{flag} must be a number, got {value!r}") from None
    if not math.isfinite(number) or (kind is int and number != int(number)):
        raise ValueError(f"{flag} must be {'a whole' if kind is int else 'a finite'} number, got {value!r}")
    return kind(number)


_DEFAULTS = RegistrationOptions()

KNOBS = (
    Knob("fsm_low", float, _DEFAULTS.energy.fsm_low, 0.0, None, "Smoothness Low",
         "Displacement smoothness below which a vertex follows the scan fully", "4.5.2", "--fsm-low",
         "energy.fsm_low", "SMOOTHNESS"),
    Knob("wsmooth", float, _DEFAULTS.energy.wsmooth, 0.0, None, "Smooth Weight",
         "Data weight of vertices of medium smoothness", "4.5.2", "--wsmooth", "energy.wsmooth",
         "WEIGHT"),
    Knob("norm_cos", float, _DEFAULTS.norm_cos, 0.0, 1.0, "Grazing Cosine",
         "Ignore scan areas seen at a cosine below this (0: keep all)", "B.4.2", "--norm-cos", "norm_cos",
         "COSINE"),
    Knob("no_rec", bool, _DEFAULTS.no_rec, label="No Model Fit",
         help="Skip the model fit: start from the reference itself", section="4.3", flag="--no-rec",
         field="no_rec"),
    Knob("expression_sigma", float, _DEFAULTS.expression_sigma, 0.0, 4.0, "Expression Prior",
         "Strength of the model's expression part, its prior standard deviation in the model's own "
         "(1: as built; smaller follows the scan's expression less; 0: identity only)", "2.1.1, 4.3",
         "--expression-sigma", "expression_sigma", "SIGMA"),
    Knob("expression_min_gain", float, _DEFAULTS.expression_min_gain, 0.0, 1.0, "Expression Fallback",
         "Register with the identity part alone when the expression part explains less than this "
         "share of what the identity part leaves of the scan's surface (and too little of its "
         "placed landmarks: an expression outside the model; 0: never)", "4.3",
         "--expression-fallback", "expression_min_gain", "SHARE"),
    Knob("expression_min_landmark_gain", float, _DEFAULTS.expression_min_landmark_gain, 0.0, 1.0,
         "Fallback Landmarks",
         "... and less than this share of what it leaves of the distances to the landmarks placed "
         "by hand or read from a file (detected landmarks do not count)", "4.3",
         "--expression-fallback-landmarks", "expression_min_landmark_gain", "SHARE"),
    Knob("fill_with_expression", bool, _DEFAULTS.fill_with_expression, label="Fill with Expression",
         help="Fill the parts the scan lacks from the expression model too; right for a model built "
              "from complete shapes, not for one built from registrations, which knows only its own "
              "fills there", section="3, 4.7.1", flag="--fill-with-expression",
         field="fill_with_expression"),
)
"""The registration knobs, in the panel's order."""

TEXTURE_SIZE = Knob("texture_size", int, DEFAULT_TEXTURE_SIZE, 64, 8192, "Texture Size",
                    "Side of the registered texture in pixels", "4.6", "--tsize", metavar="PIXELS")
"""The side of a registered texture (the batch's and Register Scan's, not an option of
:func:`~facemorph_addon.registration.pipeline.register`)."""


def options_from_knobs(values, **more):
    """:class:`RegistrationOptions` from ``values`` (a mapping or an object with one attribute
    per knob, e.g. parsed arguments or scene settings), every knob checked; ``more`` sets
    further fields.

    Raises
    ------
    ValueError
        Naming the first knob out of its range.
    """
    get = values.get if isinstance(values, Mapping) else (lambda name: getattr(values, name))
    options = RegistrationOptions(**more)
    for knob in KNOBS:
        options = _with_field(options, knob.field.split("."), knob.check(get(knob.name)))
    return options


def _with_field(options, path, value):
    """``options`` (a dataclass) with the nested field ``path`` set to ``value``."""
    head, *rest = path
    return replace(options, **{head: _with_field(getattr(options, head), rest, value) if rest else value})


def check_options(options):
    """Check every knob of ``options`` (a :class:`RegistrationOptions`); return it.

    Raises
    ------
    ValueError
        Naming the first knob out of its range.
    """
    for knob in KNOBS:
        knob.check(knob.value_in(options))
    return options


def options_record(options):
    """The options as a JSON-ready dict (nested options as dicts), without ``debug``: what
    a batch's summaries record, so a folder is resumed only with the options it was
    registered with."""
    def plain(value):
        if hasattr(value, "__dataclass_fields__"):
            return {field.name: plain(getattr(value, field.name)) for field in fields(value)}
        return list(value) if isinstance(value, tuple) else value
    record = plain(options)
    record.pop("debug", None)
    return record
