"""The batch registration driver: every job that registers scans goes through
:func:`register_batch` (the ``register`` command line, Register Scan, the benchmarks and
the tests).

Scans are :class:`BatchScan` records: a name, a loader callable that returns the scan's
arrays (:class:`ScanData`), the labels bootstrapping uses and the fingerprint of their
source. With ``bootstrap`` the model grows from each registered scan before the next
one (thesis 4.2, the rule of :mod:`.bootstrapping`), and every pass after the first
registers each scan again with the model of the other persons' results. A *store*
(for example :class:`~.results_folder.ResultsFolder`) keeps each result and knows which
scans are done already (resume state). Any exception of one scan becomes a failed
:class:`ScanOutcome` with its message; the batch goes on.

Scans whose registrations do not depend on each other (every scan without
``bootstrap``, every scan of a later pass) go through ``map_scans``, a ``map``-like
callable (default: the built-in, serial), so an executor can run them in parallel. The
function it maps (:class:`_PassRun`) holds what the scans of a pass share (the reference,
the registration setup, the options, how to get each scan's model) and the items
(:class:`_Job`) only what differs, so an executor that sends work over a network sends
the function once per worker and about 2 kB per scan (a ``loader`` that every scan
needs, such as a landmark detection template, goes with the function); ``returned`` says
how much of each registration comes back, and is applied where the scan was registered.
With ``write_where_registered`` the store goes with the function too: each scan's outputs
are written where it was registered (a Dask worker that sees the store's folder), and only
its outcome comes back.
"""

import time
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from .bootstrapping import bootstrapped_model, other_persons_model
from .cancellation import RegistrationCancelled
from .options import RegistrationOptions, check_options
from .pipeline import prepare, register


@dataclass(frozen=True)
class ScanData:
    """What a scan's loader returns: the arguments of
    :func:`~facemorph_addon.registration.pipeline.register`, and anything the store needs
    to write its outputs (``source``, e.g. the scan's texture)."""

    vertices: np.ndarray
    faces: np.ndarray
    landmarks: dict
    colors: np.ndarray = None
    exclude: np.ndarray = None
    source: object = None
    detected_landmarks: tuple = ()
    """Names of the landmarks detected rather than placed by the user (in the summary; no
    evidence for the expression fallback, :func:`~.pipeline.register`)."""
    landmark_source: str = ""
    """Where the landmarks came from, named in messages about them
    (``"landmarks from 'anna.landmarks.json'"``; :func:`~.pipeline.register`)."""
    texture: np.ndarray = None
    """The scan's registered texture, (H, W, C) uint8, once registered where the scan was
    (:func:`~.results_folder.written_parts`)."""


@dataclass(frozen=True)
class BatchScan:
    """One scan of a batch.

    Attributes
    ----------
    name : str
        Its name in messages and outputs.
    load : callable
        ``load() -> ScanData``, called when the scan is registered (so a batch holds
        one scan in memory at a time). Its exceptions fail this scan only.
    person : str or None
        Who was scanned (None: a person of its own); bootstrapping pairs a person's
        expressions with their neutral face.
    expression : str or None
        ``"neutral"`` or None for a neutral face, else the expression's name.
    fingerprint : dict
        What identifies the source (e.g. path, size and hash of each input file); a
        store counts a scan as done only when its recorded fingerprint matches.
    """

    name: str
    load: object
    person: str = None
    expression: str = None
    fingerprint: dict = field(default_factory=dict)

    @property
    def label(self):
        """``(person, expression)`` for :func:`~.bootstrapping.bootstrapped_model`."""
        return self.person, self.expression

    @classmethod
    def from_arrays(cls, vertices, faces, landmarks, *, colors=None, exclude=None, name="scan",
                    person=None, expression=None, detected_landmarks=()):
        """A scan already in memory (its loader returns the arrays given)."""
        return cls(name, partial(ScanData, vertices, faces, landmarks, colors, exclude,
                                 detected_landmarks=tuple(detected_landmarks)), person, expression)


@dataclass
class ScanOutcome:
    """What happened to one scan (in the last pass that reached it).

    Attributes
    ----------
    name : str
    status : str
        ``"ok"``, ``"skipped"`` (done already) or ``"failed"``.
    seconds, cpu_seconds : float
        Wall-clock and processor time of loading and registering.
    median_distance : float
        Median distance to the scan of the vertices with data, in reference units.
    no_data_percent : float
    message : str
        Why it failed or was skipped.
    bootstrap_pass : int
        The pass (1 without bootstrapping).
    shape : ndarray, shape (n, 3), or None
        The registered shape in the reference frame (``model_vertices``), also of a
        skipped scan whose store restored it; what bootstrapping grows the model with.
    result : RegistrationResult or None
        Kept only with ``keep_results``.
    model_components : tuple of int
        ``(identity, expression)`` components of the model it was registered with.
    cpu_seconds : float
    warnings : tuple of str
        What a registered scan's user should know (``RegistrationResult.warnings``: repaired
        input problems, landmark names that do not match the reference's).
    """

    name: str
    status: str
    seconds: float = 0.0
    median_distance: float = float("nan")
    no_data_percent: float = float("nan")
    message: str = ""
    bootstrap_pass: int = 1
    shape: np.ndarray = None
    result: object = None
    model_components: tuple = (0, 0)
    cpu_seconds: float = 0.0
    warnings: tuple = ()


@dataclass(frozen=True)
class Finished:
    """A store's record of a scan done already: its pass, registered shape (or None) and the
    figures its summary recorded (NaN when it recorded none)."""

    bootstrap_pass: int
    shape: np.ndarray = None
    median_distance: float = float("nan")
    no_data_percent: float = float("nan")


@dataclass(frozen=True)
class BatchResult:
    """The outcome of every scan (in the given order) and the final model."""

    outcomes: list
    model: object

    @property
    def failed(self):
        """The failed outcomes."""
        return [outcome for outcome in self.outcomes if outcome.status == "failed"]


@dataclass(frozen=True)
class _Job:
    """One scan of a pass to register: what differs from scan to scan (small, picklable)."""

    scan: BatchScan
    index: int
    bootstrap_pass: int


def _the_model(model, index):
    """``model``, whatever the scan (the ``model_of`` of a pass with one model)."""
    return model


@dataclass(frozen=True)
class _PassRun:
    """``run(job) -> (outcome, data)``: registers the scans of one pass (picklable).

    Attributes
    ----------
    reference : Reference
    setup : RegistrationSetup or None
        Prepared for the pass's one model (None: prepared per scan, each has its own).
    model_of : callable
        ``model_of(index)``: the model scan ``index`` is registered with.
    options : RegistrationOptions
    texture_model : TextureModel or None
    cancelled, stage_finished : callable or None
        As for :func:`~.pipeline.register`.
    returned : callable or None
        ``returned(outcome, data) -> (outcome, data)``: what of a registration is given
        back (None: everything); not applied with a ``store``.
    loader : callable or None
        ``loader(scan) -> ScanData`` (None: ``scan.load()``).
    store : object or None
        The batch's store, to write each result here (:func:`_saved`); only the outcome
        comes back then, without its result (and without its shape unless ``keep_shape``).
    keep_shape : bool
        With a ``store``: give the registered shape back (bootstrapping grows models from it).
    """

    reference: object
    setup: object
    model_of: object
    options: RegistrationOptions
    texture_model: object
    cancelled: object = None
    stage_finished: object = None
    returned: object = None
    loader: object = None
    store: object = None
    keep_shape: bool = True

    def __call__(self, job):
        outcome, data = _run_job(self, job)
        if self.store is not None:
            outcome = _saved(self.store, job.scan, data, outcome)
            return replace(outcome, result=None, shape=outcome.shape if self.keep_shape else None), None
        if self.returned is None:
            return outcome, data
        try:
            return self.returned(outcome, data)
        except Exception as error:  # e.g. its texture: fails this scan only
            return _failed(job, error, outcome.seconds, "after registering: "), None


def model_components(model):
    """``(identity, expression)`` component counts of a model ((0, 0) without one)."""
    if model is None:
        return 0, 0
    return (model.identity.n_components,
            model.expression.n_components if model.expression is not None else 0)


def _run_job(run, job):
    """``(outcome, data)``: the registration of one scan of ``run``'s pass, or its failed
    outcome (any exception but a cancellation) and None."""
    started, cpu = time.perf_counter(), time.process_time()
    try:
        model = run.model_of(job.index)
        data = run.loader(job.scan) if run.loader is not None else job.scan.load()
        result = register(data.vertices, data.faces, data.landmarks, run.reference, model,
                          scan_colors=data.colors, exclude=data.exclude, options=run.options,
                          name=job.scan.name, setup=run.setup, cancelled=run.cancelled,
                          stage_finished=run.stage_finished,
                          texture_model=run.texture_model, detected_landmarks=data.detected_landmarks,
                          landmark_source=data.landmark_source)
    except RegistrationCancelled:
        raise
    except Exception as error:  # any failure of one scan fails that scan only
        return _failed(job, error, time.perf_counter() - started), None
    with_data = ~result.no_data
    median = (float(np.median(result.distance[with_data])) * result.alignment.transform.scale
              if with_data.any() else float("nan"))
    outcome = ScanOutcome(job.scan.name, "ok", time.perf_counter() - started, median,
                          100.0 * float(result.no_data.mean()), bootstrap_pass=job.bootstrap_pass,
                          shape=result.model_vertices, result=result,
                          model_components=model_components(model),
                          cpu_seconds=time.process_time() - cpu, warnings=tuple(result.warnings))
    return outcome, data


def _failed(job, error, seconds=0.0, stage=""):
    """The failed outcome of ``job`` with the error's message (after ``stage``, e.g.
    ``"after registering: "``)."""
    message = str(error) if isinstance(error, (ValueError, OSError)) and str(error) \
        else f"{type(error).__name__}: {error}"
    prefix = f"bootstrap pass {job.bootstrap_pass}: " if job.bootstrap_pass > 1 else ""
    return ScanOutcome(job.scan.name, "failed", seconds, message=prefix + stage + message,
                       bootstrap_pass=job.bootstrap_pass)


def _saved(store, scan, data, outcome):
    """``outcome`` once ``store`` saved it, or, when that fails, the scan's failed outcome
    (``writing its results: ...``); a failed outcome as it is."""
    if outcome.status != "ok" or store is None:
        return outcome
    try:
        store.save(scan, data, outcome.result, outcome)
    except Exception as error:  # a scan whose outputs cannot be written has failed
        return ScanOutcome(outcome.name, "failed", outcome.seconds, message=f"writing its results: {error}",
                           bootstrap_pass=outcome.bootstrap_pass)
    return outcome


class _Batch:
    """The state of one :func:`register_batch` call."""

    def __init__(self, scans, reference, model, options, grow_identity, texture_model, store,
                 progress, keep_results, accept, cancelled, stage_finished, returned, loader,
                 write_where_registered, bootstrap):
        self.scans, self.reference, self.initial = scans, reference, model
        self.write_where_registered, self.bootstrap = write_where_registered, bootstrap
        self.options, self.grow_identity, self.texture_model = options, grow_identity, texture_model
        self.store, self.progress, self.keep_results = store, progress, keep_results
        self.accept, self.cancelled, self.returned, self.loader = accept, cancelled, returned, loader
        self.stage_finished = stage_finished
        self.labels = [scan.label for scan in scans]
        self.shapes = [None] * len(scans)
        self.outcomes = [None] * len(scans)

    def job(self, index, bootstrap_pass):
        return _Job(self.scans[index], index, bootstrap_pass)

    def run(self, model_of, setup):
        """The :class:`_PassRun` of a pass whose scans get ``model_of(index)``."""
        return _PassRun(self.reference, setup, model_of, self.options, self.texture_model,
                        self.cancelled, self.stage_finished, self.returned, self.loader,
                        self.store if self.write_where_registered else None, self.bootstrap)

    def finished(self, index, bootstrap_pass):
        """The store's record of scan ``index`` if it is done up to ``bootstrap_pass``."""
        done = self.store.finished(self.scans[index]) if self.store is not None else None
        return done if done is not None and done.bootstrap_pass >= bootstrap_pass else None

    def skip(self, index, done, bootstrap_pass):
        message = "already registered" if bootstrap_pass == 1 else f"bootstrap pass {bootstrap_pass} already done"
        self.record(index, ScanOutcome(self.scans[index].name, "skipped", message=message,
                                       bootstrap_pass=done.bootstrap_pass, shape=done.shape,
                                       median_distance=done.median_distance,
                                       no_data_percent=done.no_data_percent), None)

    def record(self, index, outcome, data):
        """Save an outcome unless it was where it was registered (a store failure fails the
        scan), keep its shape, report it."""
        if not self.write_where_registered:
            outcome = _saved(self.store, self.scans[index], data, outcome)
        if outcome.shape is not None and (self.accept is None or outcome.result is None
                                          or self.accept(outcome.result)):
            self.shapes[index] = outcome.shape
        self.outcomes[index] = outcome
        if self.progress is not None:
            self.progress(outcome, index, len(self.scans))
        if not self.keep_results:
            outcome.result = None

    def grown(self, shapes=None):
        return bootstrapped_model(self.initial, self.reference, self.labels,
                                  self.shapes if shapes is None else shapes, self.grow_identity)


def register_batch(scans, reference, model=None, *, options=RegistrationOptions(), bootstrap=False,
                   grow_identity=True, passes=1, texture_model=None, setup=None, store=None,
                   progress=None, keep_results=False, accept=None, cancelled=None, stage_finished=None,
                   map_scans=map, grow_first_pass=True, returned=None, loader=None,
                   write_where_registered=False):
    """Register a list of scans, optionally growing the model as they register.

    Parameters
    ----------
    scans : sequence of BatchScan
        With ``bootstrap``, list a person's neutral face before their expressions
        (:func:`~.bootstrapping.neutral_first`): an expression joins the model only
        once its person's neutral face has.
    reference : Reference
    model : FaceModel, optional
        The initial model.
    options : RegistrationOptions
        Checked (:func:`~.options.check_options`) before the first scan.
    bootstrap : bool
        Grow the model by each registered scan before the next (thesis 4.2).
    grow_identity : bool
        Neutral faces join the identity model too (else only the expression model grows).
    passes : int
        With ``bootstrap``, how often the whole list is registered (the iterated
        bootstrapping of [VJP97]): every pass after the first registers each scan
        that has a registered shape again, with the initial model grown by the other
        persons' shapes of the pass before (and, for an expression, by its person's
        neutral face; :func:`~.bootstrapping.other_persons_model`). A scan that fails
        in a later pass keeps its shape (and its store outputs) of the pass before.
    texture_model : TextureModel, optional
    setup : RegistrationSetup, optional
        From :func:`~.pipeline.prepare` for ``reference``, ``model`` and ``options``, to
        reuse (prepared here otherwise).
    store : object, optional
        ``store.finished(scan) -> Finished or None`` (resume state) and
        ``store.save(scan, data, result, outcome)`` (write one result); without one
        nothing is written and nothing is skipped.
    progress : callable, optional
        ``progress(outcome, index, count)`` after each scan of each pass; the outcome
        holds its :class:`~.pipeline.RegistrationResult` during the call (not with
        ``write_where_registered``).
    keep_results : bool
        Keep each result in its outcome after that (memory!).
    accept : callable, optional
        ``accept(result) -> bool``: whether a result's shape may grow the model
        (default: every successful one).
    cancelled : callable, optional
        As for :func:`~.pipeline.register` (checked at every safe point of every scan); a
        cancellation stops the batch: :class:`~.cancellation.RegistrationCancelled`
        propagates, the scan it stopped is neither failed nor recorded.
    stage_finished : callable, optional
        As for :func:`~.pipeline.register`, for every scan (progress).
    map_scans : callable
        ``map_scans(function, items)``: an iterable of ``function(item)`` in order.
    grow_first_pass : bool
        With ``bootstrap``, grow the model scan by scan in pass 1 (the thesis; serial by
        nature). False registers pass 1 with the initial model through ``map_scans``
        (the parallel form: every pass depends only on the pass before, so the results
        do not depend on how many workers ``map_scans`` uses or in which order they finish).
    returned : callable, optional
        ``returned(outcome, data) -> (outcome, data)``, applied where each scan is
        registered: what comes back through ``map_scans`` (e.g.
        :attr:`~.results_folder.ResultsFolder.written_parts`, only what the store writes,
        for an executor whose results cross a network). Default: everything.
    loader : callable, optional
        ``loader(scan) -> ScanData``: how every scan is loaded (default: ``scan.load()``).
        It goes with what the scans of a pass share, once to each worker of an executor,
        so what it holds (e.g. a landmark detection template) does not travel with every
        scan's job.
    write_where_registered : bool
        The ``store`` goes with what the scans of a pass share and saves each result where
        the scan was registered (a Dask worker, into a folder it sees at the same path), so
        that only the outcome comes back through ``map_scans`` (its registered shape only
        with ``bootstrap``); ``returned`` is then not applied, and the outcomes hold no
        result (``keep_results`` keeps nothing; ``accept`` is not asked, as for a skipped
        scan), nor, without ``bootstrap``, a shape. A failure to write fails that scan
        only, as here.

    Returns
    -------
    BatchResult
        Outcomes of the last pass that reached each scan; the model grown by every
        registered shape (the initial one without ``bootstrap``).

    Raises
    ------
    ValueError
        If an option is out of its range or ``passes`` is not a positive integer.
    """
    if int(passes) != passes or passes < 1:
        raise ValueError(f"passes must be a positive integer, got {passes!r}")
    check_options(options)
    batch = _Batch(list(scans), reference, model, options, grow_identity, texture_model, store,
                   progress, keep_results, accept, cancelled, stage_finished, returned, loader,
                   write_where_registered, bootstrap)
    setup = setup or prepare(reference, model, options)
    if bootstrap and grow_first_pass:
        _first_pass_growing(batch, setup)
    else:
        _independent_pass(batch, range(len(batch.scans)), 1, batch.run(partial(_the_model, model), setup),
                          map_scans)
    for number in range(2, passes + 1 if bootstrap else 2):
        shapes = list(batch.shapes)
        later = partial(other_persons_model, model, reference, batch.labels, shapes, grow_identity=grow_identity)
        _independent_pass(batch, [i for i, shape in enumerate(shapes) if shape is not None], number,
                          batch.run(later, None), map_scans)
    return BatchResult(batch.outcomes, batch.grown() if bootstrap else model)


def _first_pass_growing(batch, setup):
    """Pass 1 with bootstrapping: one scan after the other, each registered with the model
    grown by the shapes before it (``setup``: prepared for the initial model)."""
    grown = batch.initial
    for index in range(len(batch.scans)):
        done = batch.finished(index, 1)
        if done is not None:
            batch.skip(index, done, 1)
        else:
            batch.record(index, *batch.run(partial(_the_model, grown), setup)(batch.job(index, 1)))
        if batch.shapes[index] is not None:
            grown = batch.grown()
            setup = prepare(batch.reference, grown, batch.options)


def _independent_pass(batch, indices, number, run, map_scans):
    """Pass ``number`` over scans that do not depend on each other's results: those done
    already are skipped, the others go through ``map_scans(run, jobs)``."""
    waiting = []
    for index in indices:
        done = batch.finished(index, number)
        if done is not None:
            batch.skip(index, done, number)
        else:
            waiting.append(index)
    jobs = (batch.job(index, number) for index in waiting)
    for index, (outcome, data) in zip(waiting, map_scans(run, jobs)):
        if outcome.status == "failed" and number > 1:
            outcome.shape = batch.shapes[index]
        batch.record(index, outcome, data)
