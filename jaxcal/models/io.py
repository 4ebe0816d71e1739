"""Model files: ``NAME.eqx`` = one JSON header line + Equinox-serialised leaves.

The header names the model kind (m1, m2, m3, m4), the jaxcal version and file format, the
hyperparameters, the normalisation, the array shapes and dtype, and the SHA-256 of the training
data, so that a file can be checked before its leaves are read: a file of another kind than asked
for, of another format or jaxcal version, or not a jaxcal model is a clear error.
"""

from __future__ import annotations

import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxcal._version import __version__
from jaxcal.errors import InvalidValueError, ModelError, check_choice
from jaxcal.fileio import atomic_write
from jaxcal.models.inputs import InputDomain, check_px_shape, host_array, padded_call
from jaxcal.models.m1 import M1
from jaxcal.models.m2_m3 import M2, M3
from jaxcal.models.m2_m3 import skeleton as net_skeleton
from jaxcal.models.m4 import M4, physics_header
from jaxcal.models.m4 import skeleton as m4_skeleton
from jaxcal.models.relocate import Relocation

FORMAT = "jaxcal-model/1"
KINDS = ("m1", "m2", "m3", "m4")


class ModelFileError(ModelError):
    """A model file cannot be loaded as asked (kind, version, format)."""


def kind_of(model) -> str:
    for kind, cls in (("m1", M1), ("m2", M2), ("m3", M3), ("m4", M4)):
        if isinstance(model, cls):
            return kind
    raise InvalidValueError(f"not a jaxcal model: {type(model).__name__}; valid kinds: {KINDS}")


def _normalisation(model) -> dict | None:
    if kind_of(model) in ("m1", "m4"):
        return None
    return {
        k: np.asarray(getattr(model, k)).tolist()
        for k in ("in_mean", "in_std", "out_mean", "out_std")
    }


def save_model(
    path,
    model,
    *,
    hyper: dict | None = None,
    data_sha256: str | None = None,
    domain: InputDomain | None = None,
    extra: dict | None = None,
    robot_sha256: str | None = None,
    robot: str | None = None,
) -> Path:
    """Write ``model`` to ``path``; ``domain`` (the screen and the calibrated area, e.g.
    ``InputDomain.from_touches(training_px, resolution)``) lets the loaded predictor check its
    inputs (``load_predictor(path, checked=True)``); ``robot_sha256``: the MJCF hash of the robot
    whose simulator targets the model gives, ``robot`` its description's name (a calibration run
    refuses a model of another robot)."""
    path = Path(path)
    kind = kind_of(model)
    grid = getattr(model, "z", None)
    header = {
        "format": FORMAT,
        "kind": kind,
        "jaxcal_version": __version__,
        "dtype": str(np.asarray(model.z if kind == "m1" else model.in_mean).dtype),
        "grid_shape": None if grid is None else list(np.asarray(grid).shape),
        "hyper": hyper or {},
        "normalisation": _normalisation(model),
        "data_sha256": data_sha256,
        "input_domain": None if domain is None else domain.to_dict(),
        "robot_mjcf_sha256": robot_sha256,
        "robot_name": robot,
        **(extra or {}),
    }
    if kind == "m4":
        header["m4"] = physics_header(
            model.physics,
            int(model.touch_px.shape[0]),
            model.mlp.width_size,
            0 if model.data is None else int(model.hull_px.shape[0]),
        )
    with atomic_write(path, "model file") as f:  # a failed write keeps the old file
        f.write(json.dumps(header).encode() + b"\n")
        eqx.tree_serialise_leaves(f, model)
    return path


def read_header(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    with open(path, "rb") as f:
        line = f.readline()
    try:
        header = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        header = None
    if not isinstance(header, dict) or not str(header.get("format", "")).startswith(
        "jaxcal-model/"
    ):
        raise ModelFileError(f"{path}: not a jaxcal model file (no '{FORMAT}' header)")
    return header


def _skeleton(header: dict):
    # float64 files load as float32 where JAX runs without x64 (the caller's choice)
    dtype = jnp.dtype(header["dtype"]) if jax.config.jax_enable_x64 else jnp.dtype(jnp.float32)
    kind = header["kind"]
    if kind == "m4":
        return m4_skeleton(header, dtype)
    grid_shape = header.get("grid_shape") or None
    if kind == "m1":  # shapes only: the leaves are read from the file
        nx, ny = grid_shape
        s = lambda *shape: jax.ShapeDtypeStruct(shape, dtype)  # noqa: E731
        return M1(s(3, 2), s(nx), s(ny), s(nx, ny))
    return net_skeleton(kind, dtype, grid_shape)


def _read_leaf(f, like):
    """Equinox's reading of one leaf, with a device copy for JAX arrays in place of its
    ``jnp.asarray`` (a compiled program per array shape)."""
    if not isinstance(like, (jax.Array, jax.ShapeDtypeStruct)):
        return eqx.default_deserialise_filter_spec(f, like)
    out = np.load(f)
    if out.dtype == "V2":  # bfloat16, as jnp.load reads it
        out = out.view(jnp.bfloat16)
    return jax.device_put(host_array(out))


def load_model(path, kind: str | None = None):
    """(model, header) from ``path``; ``kind`` (m1 | m2 | m3 | m4) if the caller needs that kind."""
    header = read_header(path)
    if header["format"] != FORMAT:
        raise ModelFileError(
            f"{path}: file format {header['format']!r}, this jaxcal reads only {FORMAT!r} "
            f"(jaxcal {__version__}): load it with the jaxcal that wrote it, or retrain it"
        )
    if header.get("jaxcal_version") != __version__:
        raise ModelFileError(
            f"{path}: written by jaxcal {header.get('jaxcal_version')}, this is jaxcal "
            f"{__version__}: retrain it (jaxcal train) with this version"
        )
    check_choice("model kind in the file", header.get("kind"), KINDS)
    if kind is not None:
        check_choice("model kind", kind, KINDS)
        if header["kind"] != kind:
            raise ModelFileError(f"{path} holds a {header['kind']} model, not {kind}")
    with open(path, "rb") as f:
        f.readline()
        try:
            model = eqx.tree_deserialise_leaves(f, _skeleton(header), _read_leaf)
        except Exception as exc:  # numpy/equinox raise several kinds on short or foreign data
            raise ModelFileError(
                f"{path}: its {header['kind']} parameters are truncated or corrupt "
                f"({type(exc).__name__}); the header is whole, the data after it is not. "
                "Write the file again (jaxcal train)"
            ) from None
    return model, header


def load_predictor(path, kind: str | None = None, *, checked: bool = False, margin_px=0.0):
    """A jitted function: touch pixels (..., 2) -> simulator target xyz (..., 3) [m], robot
    frame. Pure JAX: composable with the caller's ``jax.jit``, ``vmap`` and ``grad``; called
    eagerly, it compiles once per class of batch sizes (the rows padded to a power of two).

    Input: a last dimension other than 2 is a :class:`~jaxcal.errors.ShapeError` when the
    function is traced. Values are not checked there (a jitted function cannot raise on them):
    NaN or inf pixels give NaN (or inf) targets, and pixels off the screen or outside the
    calibrated area give extrapolated targets, M1 and the networks continuing linearly and the
    height grid clamped at its edge (a pixel far off the screen can give a target a metre
    away). ``predict.domain.contains(px)`` is a jittable mask of the valid inputs (finite, on
    the screen, inside the calibrated area), where the file records its domain
    (``predict.domain`` is None for files saved without one).

    ``checked=True`` returns a host function instead that checks every value first and raises
    :class:`~jaxcal.errors.InvalidValueError` on NaN/inf, on pixels off the screen and on pixels
    further than ``margin_px`` outside the calibrated area (the convex hull of the training
    touches), then calls the jitted one; it cannot run inside ``jax.jit``.

    A file written by :func:`jaxcal.runs.relocation.relocate_model` (a screen that moved)
    records a relocation T: the predictor is then ``model(T(px))`` (z plus the relocation's
    dz), and its domain is the screen's bounds on the pixels given and the calibrated area on
    T(px).

    Attributes of the returned function: ``model``, ``header``, ``domain`` and ``relocation``
    (a :class:`~jaxcal.models.relocate.Relocation`, None where the file records none)."""
    model, header = load_model(path, kind)
    d = header.get("input_domain")
    domain = None if d is None else InputDomain.from_dict(d).with_margin(margin_px)
    relocation = Relocation.from_header(header)
    if relocation is not None and domain is not None:
        domain = relocation.domain(domain)

    @jax.jit
    def jitted(px):
        px = check_px_shape(px)
        if relocation is None:
            return model(px)
        return relocation.apply_out(model(relocation.apply_px(px)))

    def predict(px):  # eagerly: one compiled program per class of batch sizes
        return padded_call(lambda _, p: jitted(p), None, px)

    predict.model, predict.header, predict.domain = model, header, domain
    predict.relocation = relocation
    if not checked:
        return predict
    if domain is None:
        raise ModelFileError(
            f"{path} records no input domain (screen resolution, calibrated area), so its "
            "inputs cannot be checked: retrain it with this jaxcal (jaxcal train), or load it "
            "with checked=False"
        )

    def checked_predict(px):
        return predict(domain.check(px))

    checked_predict.model, checked_predict.header, checked_predict.domain = model, header, domain
    checked_predict.relocation = relocation
    return checked_predict
