"""The main job: from a blurred photo and its motion log to a restored photo.

``deblur(blurred, field, method=...)`` deconvolves with a known :class:`PSFField`;
:func:`restore` goes the whole way from ``(ImuLog, Camera, exposure)``: plan, PSF field,
deconvolution, each step timed. :class:`Deblur` is the ``nn.Module`` over the same functions.
"""

from __future__ import annotations

import inspect
import time
import warnings
from dataclasses import dataclass, field as dc_field, fields, replace
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, Union

import torch

from .._check import as_image_batch, check_type, yaml_mapping
from .. import deconv
from ..photo.color import describe_linear, linear_to_srgb, resolve_linear, srgb_to_linear
from ..deconv import DEFAULT_METHOD
from ..errors import ConfigError, InputValueError, ShapeError, TorchDeblurWarning
from ..psf.field import PSFField
from .plan import FIELD_TOLERANCE, Decision, Plan, make_plan
from ..psf.paths import psf_field
from ..deconv.saturation import SATURATION_DILATION, SATURATION_LEVEL, saturation_mask
from ..deconv.weights import NOISE_WEIGHTS, noise_level, tensor_noise
from ..photo.regularisation import AMPLIFICATION_LIMIT, PSF_UNCERTAINTY, REGULARISERS, effective_noise, noise_amplification

PIPELINE_DIR = Path(__file__).resolve().parents[1] / "configs" / "pipelines"


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of one pipeline (``configs/pipelines/*.yaml``).

    Attributes:
        name: for reports.
        method: deconvolver name (see :data:`torchdeblur.deconv.METHODS`).
        method_options: keyword arguments of that deconvolver.
        photo_method: the deconvolver for a photo (:func:`restore` with ``info``, or
            ``linear=True``), with ``photo_method_options``; ``None``: ``method`` (with
            ``method_options``). A tensor without ``info`` (rendered, synthetic) always gets ``method``.
        photo_method_options: keyword arguments of ``photo_method`` (the default pipeline's:
            Richardson-Lucy's multiscale start, ``levels: auto``, ``num_iter: auto``).
        spatial: ``"windows"`` (overlapping regions blended with the forward model's
            partition of unity) or ``"seed"`` (the thesis: the whole image once per PSF, hard
            stitch).
        grid: ``(gh, gw)``, or ``None`` for the plan's choice.
        integrator: ``"so3"`` or ``"seed"``.
        max_step: pixels between path samples.
        translation_threshold, field_tolerance, blur_threshold: the plan's thresholds, pixels.
        time_budget: seconds the deconvolution may take by the plan's estimate (``None``: no
            limit); the plan keeps the most accurate field representation within it.
        memory_budget: GiB it may hold (``None``: half the memory available when it starts).
        psf_uncertainty: fraction by which the PSFs' length may be off; with the noise level it
            sets the method's weight for a photo where the options do not
            (:func:`~torchdeblur.regularisation.effective_noise`); ``0``: the noise alone.
        safeguard: check each result (:func:`~torchdeblur.regularisation.noise_amplification`)
            and strengthen the prior while it fails (see :func:`restore`).
    """

    name: str = "default"
    method: str = DEFAULT_METHOD
    method_options: Dict[str, Any] = dc_field(default_factory=dict)
    photo_method: Optional[str] = None
    photo_method_options: Dict[str, Any] = dc_field(default_factory=dict)
    spatial: str = "windows"
    grid: Optional[Tuple[int, int]] = None
    integrator: str = "so3"
    max_step: float = 0.25
    translation_threshold: float = 0.1
    field_tolerance: float = FIELD_TOLERANCE
    blur_threshold: float = 0.5
    time_budget: Optional[float] = None
    memory_budget: Optional[float] = None
    psf_uncertainty: float = PSF_UNCERTAINTY
    safeguard: bool = True

    @classmethod
    def load(cls, config: Union[str, Path, "PipelineConfig", None] = None) -> "PipelineConfig":
        """A config by name (``"default"``, ``"fast"``, ``"quality"``, ``"seed"``) or YAML path.

        Raises:
            ConfigError: unknown name, unreadable file, unknown keys.

        Example:
            >>> PipelineConfig.load("fast").method
            'wiener'
        """
        if config is None:
            config = "default"
        if isinstance(config, PipelineConfig):
            return config
        path, data = yaml_mapping(config, PIPELINE_DIR, "config", "pipeline config")
        allowed = {f.name for f in fields(cls)}
        unknown = set(data) - allowed
        if unknown:
            raise ConfigError(f"pipeline config {str(path)!r} has unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}")
        if data.get("grid") is not None:
            data["grid"] = tuple(data["grid"])
        data.setdefault("name", path.stem)
        data["method_options"] = dict(data.get("method_options") or {})
        data["photo_method_options"] = dict(data.get("photo_method_options") or {})
        return cls(**data)


def deblur(
    blurred: torch.Tensor,
    field: PSFField,
    method: str = DEFAULT_METHOD,
    *,
    options: Optional[Dict[str, Any]] = None,
    spatial: str = "windows",
    linear: Union[str, bool] = "auto",
) -> torch.Tensor:
    """Deconvolve an image blurred by a known spatially-variant PSF.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` floating point, values in [0, 1].
        field: :class:`PSFField` with ``image_size == (H, W)``; kernels ``(gh, gw, k, k)`` or
            ``(B, gh, gw, k, k)``.
        method: a name of :data:`torchdeblur.deconv.METHODS`: ``"hyper_laplacian"`` (the
            default, :data:`torchdeblur.deconv.DEFAULT_METHOD`, as in :class:`Deblur` and the
            default pipeline), ``"wiener"`` (the fastest), ``"richardson_lucy"``,
            ``"total_variation"``, ``"unsupervised_wiener"`` or ``"unsupervised_wiener_skimage"``
            (the scikit-image reference path).
        options: keyword arguments of the method, its one signature (``weight``,
            ``num_iter``, ``border``, ``callback`` and its own; e.g. ``{"num_iter": 30}``).
        spatial: ``"windows"`` (default) or ``"seed"`` (the thesis' hard stitch, for comparison).
        linear: ``True``: ``blurred`` is sRGB-encoded; it is linearised
            (:func:`~torchdeblur.color.srgb_to_linear`), deblurred in linear light, where blur
            is a sum of light, and re-encoded. ``False`` or ``"auto"`` (default): a tensor is
            deblurred as given (taken as linear light; see
            :func:`~torchdeblur.color.resolve_linear`: ``"auto"`` linearises only photos read
            from files, in :func:`restore`).

    Returns:
        The restored image, the layout of ``blurred`` (in its encoding).

    Raises:
        ShapeError, InputValueError, InputTypeError: bad image, field, method or ``linear``.
    """
    check_type(field, PSFField, "field")
    return in_light(blurred, resolve_linear(linear),
                    lambda x: deconv.deblur_field(x, field, method=method, spatial=spatial, **(options or {})))


def in_light(image: torch.Tensor, linearise: bool, fn) -> torch.Tensor:
    """``fn(image)`` in linear light: ``linear_to_srgb(fn(srgb_to_linear(image)))`` if
    ``linearise``, else ``fn(image)``."""
    if not linearise:
        return fn(image)
    return linear_to_srgb(fn(srgb_to_linear(image)))


@dataclass(frozen=True)
class Restoration:
    """What :func:`restore` did.

    Attributes:
        image: the restored image, the layout of the input.
        field: the PSF field used (``None`` where deconvolution was skipped).
        plan: the plan, with its decisions.
        seconds: time per stage (``"plan"``, ``"psf"``, ``"deconvolution"``).
        linearised: whether the image was deblurred in linear light (linearised from sRGB and
            re-encoded); the plan's ``"colour"`` decision says so too.
    """

    image: torch.Tensor
    field: Optional[PSFField]
    plan: Plan
    seconds: Dict[str, float]
    linearised: bool = False


def restore(
    blurred: torch.Tensor,
    log,
    camera,
    exposure: Tuple[float, float],
    *,
    distance: Optional[float] = None,
    config: Union[str, Path, PipelineConfig, None] = None,
    linear: Union[str, bool] = "auto",
    info=None,
) -> Restoration:
    """The whole pipeline: plan, PSF field from the IMU log, deconvolution.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` in [0, 1]; ``H, W`` must equal
            ``camera.image_size``.
        log: :class:`~torchdeblur.imu.ImuLog` covering the exposure.
        camera: :class:`~torchdeblur.camera.Camera`.
        exposure: ``(t_start, t_end)`` camera time, seconds.
        distance: scene distance, metres (``None`` = far).
        config: pipeline name, path or :class:`PipelineConfig`.
        linear: ``"auto"`` (default): linearise where ``info`` says the photo is sRGB-encoded
            (read by :func:`~torchdeblur.io.read_image` from an 8- or 16-bit JPEG, PNG or TIFF
            without a linear tag); a tensor without ``info`` is taken as linear light. ``True``:
            the values are sRGB-encoded, linearise them; ``False``: deblur them as given. A
            linearised photo is deblurred in linear light and re-encoded; the plan's
            ``"colour"`` decision says which was done.
        info: the :class:`~torchdeblur.io.PhotoInfo` of the photo, or ``None``.

    Method: a photo (``info`` given, or ``linear=True``) is deconvolved with the config's
    ``photo_method`` where it has one (the default pipeline: Richardson-Lucy with its
    total-variation term, see ``configs/pipelines/default.yaml``; plan decision ``"method"``),
    anything else with its ``method``. Where the photo method fits no grid within the
    config's ``time_budget`` by the plan's estimate (Richardson-Lucy's 60 operator
    applications on a 12 MP photo) and ``method`` does, ``method`` is used, and the decision
    says so.

    Regularisation and safeguard (``spatial="windows"``, methods of
    :data:`~torchdeblur.regularisation.REGULARISERS` whose weight the options leave unset): for
    a photo (``info`` given, or ``linear=True``) the weight comes from
    :func:`~torchdeblur.regularisation.effective_noise` (its noise, measured after JPEG, and
    the config's ``psf_uncertainty``: calibrated gyros are commonly 20% off); a tensor without
    ``info`` (rendered, synthetic: its PSFs are usually the true ones) gets the method's default
    weight for its measured noise (:data:`~torchdeblur.deconv.weights.NOISE_WEIGHTS`, as
    :func:`deblur` does). Then, while the result's
    :func:`~torchdeblur.regularisation.noise_amplification` exceeds
    :data:`~torchdeblur.regularisation.AMPLIFICATION_LIMIT`, the noise level is doubled (the
    prior strengthened) and the deconvolution run again, at most :data:`SAFEGUARD_STEPS` times;
    a result still failing is not returned: the input is, with a warning. Each step is a
    decision of the plan (``"noise"``, ``"safeguard"``).

    Clipped highlights: a photo's deconvolver runs with ``saturation="auto"`` (pixels at or above
    :data:`~torchdeblur.deconv.saturation.SATURATION_LEVEL` out of the data term); a tensor
    without ``info`` with ``"off"`` (a rendered scene's white pixels are data: on the ``torchdeblur
    demo`` scene the mask cost the default 0.08 dB and twice the time, ``fast`` 1.1 dB and six
    times), unless the options set it (plan decision ``"saturation"``).

    Returns:
        :class:`Restoration`.
    """
    cfg = PipelineConfig.load(config)
    linearise = resolve_linear(linear, info)
    photo = info is not None or linearise
    tensor_cfg = cfg
    photo_method = photo and cfg.photo_method is not None and cfg.photo_method != cfg.method
    if photo_method:
        cfg = replace(cfg, method=cfg.photo_method, method_options=dict(cfg.photo_method_options))
    x4, _ = as_image_batch(blurred, "blurred")
    if tuple(x4.shape[-2:]) != tuple(camera.image_size):
        raise ShapeError(f"`blurred` is {tuple(x4.shape[-2:])} but `camera.image_size` is {camera.image_size}")
    seconds: Dict[str, float] = {}
    t0 = time.perf_counter()
    grids = (cfg.grid,) if cfg.grid is not None else None

    def saturation(c: PipelineConfig) -> Optional[str]:
        """The saturation option ``restore`` sets for the method (``None``: the options set it, or the method has none)."""
        if c.spatial == "windows" and "saturation" in inspect.signature(deconv.METHODS[c.method]).parameters \
                and "saturation" not in c.method_options:
            return "auto" if photo else "off"
        return None

    def planned(c: PipelineConfig) -> Plan:
        sat = saturation(c)  # costed with the plan: a mask re-solves the hyper-Laplacian's x-steps
        # a photo's weights, which the regulariser sets after the plan, are costed too
        # (Richardson-Lucy's total-variation term is half its time at 12 MP), then left for it to set
        rule = REGULARISERS.get(c.method) if c.spatial == "windows" and photo else None
        later = {} if rule is None or set(rule(1.0)) & set(c.method_options) else rule(1 / 255)
        plan = make_plan(
            log, camera, exposure, distance,
            translation_threshold=c.translation_threshold,
            field_tolerance=c.field_tolerance,
            blur_threshold=c.blur_threshold,
            method=c.method if c.spatial == "windows" else "wiener",
            method_options={**c.method_options, **later, **({} if sat is None else {"saturation": sat})},
            images=x4.shape[0],
            channels=x4.shape[1],
            time_budget=c.time_budget,
            memory_budget=None if c.memory_budget is None else int(c.memory_budget * 2**30),
            device=str(x4.device),
            **({"grids": grids} if grids else {}),
        )
        return replace(plan, method_options={k: v for k, v in plan.method_options.items() if k not in later})

    plan = planned(cfg)
    method_note = f"a photo: the pipeline's photo_method, not {tensor_cfg.method} (its method for tensors without PhotoInfo)"
    if photo_method and _over_budget(plan, cfg.time_budget):
        # the photo method on no grid within the time budget (a large photo): the tensor method, if it
        # fits or is at least estimated faster
        tensor_plan = planned(tensor_cfg)
        if tensor_plan.cost is not None and tensor_plan.cost.seconds < plan.cost.seconds:
            fits = "" if _over_budget(tensor_plan, cfg.time_budget) else " (within the budget)"
            method_note = (f"a photo, but the photo_method {cfg.method} fits no grid within the time budget "
                           f"(est. {plan.cost.seconds:.3g} s > {cfg.time_budget:g} s): {tensor_cfg.method}, est. "
                           f"{tensor_plan.cost.seconds:.3g} s{fits}")
            plan, cfg = tensor_plan, tensor_cfg
    seconds["plan"] = time.perf_counter() - t0
    if not plan.deconvolve:  # the input comes back as it is: no colour decision to state
        return Restoration(image=blurred, field=None, plan=plan, seconds=seconds)
    plan = replace(plan, decisions=plan.decisions + [
        Decision("colour", "linear" if linearise else "as given", describe_linear(linearise, info).split(": ", 1)[1])])
    t0 = time.perf_counter()
    field = psf_field(
        log, camera, exposure, plan.grid, plan.distance,
        max_step=cfg.max_step, integrator=cfg.integrator, dtype=x4.dtype, device=x4.device, motion=plan.motion,
    )
    seconds["psf"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    options = plan.method_options if cfg.spatial == "windows" else cfg.method_options
    if photo_method:
        plan = replace(plan, decisions=plan.decisions + [Decision("method", cfg.method, method_note)])
    if saturation(cfg) is not None:
        plan = replace(plan, decisions=plan.decisions + [Decision("saturation", options["saturation"], (
            f"a photo: pixels at or above {SATURATION_LEVEL} (and a {SATURATION_DILATION} px rim) are taken as "
            "clipped" if photo else "a tensor without PhotoInfo: its bright pixels are taken as data (pass "
            "saturation='auto' in the options, or info, for clipped highlights)"))])
    rule = REGULARISERS.get(cfg.method) if cfg.spatial == "windows" else None
    if rule is None or set(rule(1.0)) & set(options):
        image = deblur(blurred, field, cfg.method, options=options, spatial=cfg.spatial, linear=linearise)
    else:
        image, steps = _regularised(blurred, field, cfg, options, linearise, rule, photo)
        plan = replace(plan, decisions=plan.decisions + steps)
    seconds["deconvolution"] = time.perf_counter() - t0
    # the safeguard's last resort returns the input itself, which was not linearised
    return Restoration(image=image, field=field, plan=plan, seconds=seconds, linearised=linearise and image is not blurred)


SAFEGUARD_STEPS = 2
"""How many times :func:`restore` doubles the noise level behind the prior's weight before it
gives up and returns the input."""


def _over_budget(plan: Plan, time_budget: Optional[float]) -> bool:
    """Whether the plan's chosen deconvolution is estimated over ``time_budget`` seconds."""
    return time_budget is not None and plan.cost is not None and plan.cost.seconds > time_budget


def _regularised(blurred, field, cfg: PipelineConfig, options: dict, linearise: bool, rule, photo: bool) -> tuple:
    """Deblur with the weight from the effective noise (a photo) or the method's default (a
    tensor), strengthened while the safeguard fails.

    Returns the image (the layout and encoding of ``blurred``) and the plan's decisions."""
    x4, back = as_image_batch(blurred, "blurred")
    y = srgb_to_linear(x4) if linearise else x4
    if "saturation" in options:  # the clipped pixels found once, for the noise estimate and every attempt
        trusted = saturation_mask(y, options["saturation"])
        options = {**options, "saturation": "off" if trusted is None else trusted}
    if photo:
        eff, noise, psf = effective_noise(y, field, cfg.psf_uncertainty, options.get("saturation", "auto"))
        sigma = float(eff.max())
        steps = [Decision("noise", f"{sigma * 255:.2f}/255", (
            f"a photo: fine-band noise (JPEG-robust) {float(noise.max()) * 255:.2f}/255, PSF uncertainty "
            f"{cfg.psf_uncertainty:.0%} -> {float(psf.max()) * 255:.2f}/255; {cfg.method} with {rule(sigma, cfg.psf_uncertainty)}"))]
    else:
        noise = None
        sigma = tensor_noise(y)
        tensor_rule = NOISE_WEIGHTS.get(cfg.method, rule)
        shown = tensor_rule(sigma) or "its own per-image rule"
        steps = [Decision("noise", "method default", (
            f"a tensor without PhotoInfo: {cfg.method}'s default weight for its noise (finest band {sigma * 255:.2f}/255, "
            f"true PSFs assumed): {shown}"))]
    for attempt in range(SAFEGUARD_STEPS + 1):
        if photo:
            weight = rule(sigma, cfg.psf_uncertainty)
        else:  # the first attempt: deblur_field's own default for the noise; then the rule at the doubled level
            weight = (tensor_rule(sigma) or rule(sigma)) if attempt else {}
        out = deconv.deblur_field(y, field, method=cfg.method, spatial=cfg.spatial, **{**options, **weight})
        if not cfg.safeguard:
            return back(linear_to_srgb(out) if linearise else out), steps
        if noise is None:  # measured once, not per attempt
            noise = noise_level(y)
        amplification = float(noise_amplification(out, y, blurred_noise=noise).max())
        if amplification <= AMPLIFICATION_LIMIT:
            steps.append(Decision("safeguard", "passed", (
                f"noise amplification {amplification:.2f} <= {AMPLIFICATION_LIMIT:g}"
                + (f" after {attempt} strengthening(s)" if attempt else ""))))
            return back(linear_to_srgb(out) if linearise else out), steps
        steps.append(Decision("safeguard", "stronger prior", (
            f"noise amplification {amplification:.2f} > {AMPLIFICATION_LIMIT:g}: noise level doubled to "
            f"{2 * sigma * 255:.2f}/255")))
        sigma *= 2
    warnings.warn(
        f"every deconvolution amplified the noise more than {AMPLIFICATION_LIMIT:g}x (last {amplification:.2f}x) "
        "even with a stronger prior; the input is returned unchanged", TorchDeblurWarning, stacklevel=3)
    steps[-1] = Decision("safeguard", "input returned", steps[-1].reason + "; limit reached, the input is returned")
    return blurred, steps


class Deblur(torch.nn.Module):
    """``nn.Module`` over :func:`deblur`: the field's kernels are a buffer.

    Args:
        field: :class:`PSFField` (or pass one per call to :meth:`forward`).
        method: as :func:`deblur`.
        options: the method's keyword arguments.
        spatial: as :func:`deblur`.
        linear: as :func:`deblur` (``True``: the inputs are sRGB-encoded; deblur them in
            linear light and re-encode).

    Example:
        >>> f = PSFField.from_kernels(torch.ones(1, 1, 1, 1), (16, 16))
        >>> Deblur(f, method="wiener")(torch.rand(1, 1, 16, 16)).shape
        torch.Size([1, 1, 16, 16])
    """

    def __init__(self, field: Optional[PSFField] = None, method: str = DEFAULT_METHOD, options: Optional[Dict[str, Any]] = None,
                 spatial: str = "windows", linear: Union[str, bool] = "auto"):
        super().__init__()
        self.linear = resolve_linear(linear)
        self.method = method
        self.options = dict(options or {})
        self.spatial = spatial
        self._field = field
        if field is not None:
            check_type(field, PSFField, "field")
            self.register_buffer("kernels", field.kernels)

    def forward(self, blurred: torch.Tensor, field: Optional[PSFField] = None) -> torch.Tensor:
        """Restore ``blurred`` ``(B, C, H, W)`` with the stored field or ``field``."""
        if field is None:
            if self._field is None:
                raise InputValueError("`field` must be given to forward() when the module was built without one")
            field = replace(self._field, kernels=self.kernels)
        return deblur(blurred, field, self.method, options=self.options, spatial=self.spatial, linear=self.linear)
