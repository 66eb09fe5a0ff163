"""Which MJX physics implementation runs: ``jax`` (MJX's own) or ``warp`` (MuJoCo Warp).

Both simulate the same MJCF model through ``mujoco.mjx`` (``mjx.put_model(m, impl=...)``);
the network, the fitness and the evolution are the same JAX code either way. ``auto``
picks ``warp`` when the default JAX device is a GPU and the ``warp`` package
(``warp-lang``) imports, else ``jax``. The C MuJoCo backend does not use this choice.

MuJoCo Warp specifics handled here (see benchmarks/RESULTS.md, "MuJoCo Warp physics"):

* :func:`put_model_warp`: mujoco_warp keeps bit masks of the model's sensor types as
  Python ints (``sensor_plain_types``: bit ``mjSENS_CONTACT`` = 42 for the ERS-7's
  contact sensors) and Warp's JAX FFI hands every static scalar to ``jax.ffi.ffi_call``
  as an operand, which JAX converts to int32 without x64: ``OverflowError``. The value
  of that operand is never read (Warp takes static inputs from its own record of the
  Python value), so such ints are held as ``numpy.int64``: JAX then types the unused
  operand as int32 without a range check, and Warp still reads the exact 64-bit mask.
  x64 stays off.
* buffers: ``naconmax`` (contacts of the whole batch under ``vmap``) and ``njmax``
  (constraint rows per world) are not in the MJCF; :func:`buffer_sizes` takes them from
  the scene (MJX's own fixed contact and constraint layout per world) times the batch.
  A contact sensor's match buffer (``contact_sensor_maxmatch``) is a world's contacts.
* the solver's "iterations limit reached" print is switched off: ``impl='jax'`` runs the
  same fixed ``opt.iterations`` without a message (tests/test_warp.py compares them).
"""
from __future__ import annotations

import importlib.util
import sys

import numpy as np

PHYSICS = ("auto", "jax", "warp")

#: the message when ``warp`` is asked for and cannot be imported
MISSING_WARP = ("physics 'warp' needs the warp-lang package: pip install 'warp-lang>=1.20.1' "
                "(or pip install -e '.[gpu]'); or choose --physics jax")

_INT32 = 2 ** 31


def warp_available() -> bool:
    """Whether ``warp`` (warp-lang) and MJX's Warp bridge import."""
    if importlib.util.find_spec("warp") is None:
        return False
    try:
        import mujoco.mjx.warp  # noqa: F401   (imports warp and mujoco_warp)
        import warp  # noqa: F401
    except Exception:
        return False
    return True


def resolve(physics: str, device=None) -> str:
    """``"jax"`` or ``"warp"`` for a config value (``auto`` | ``jax`` | ``warp``).

    auto: warp on a GPU (``device``, default ``jax.devices()[0]``) when warp imports,
    else jax. Raises ValueError for another name and ImportError (:data:`MISSING_WARP`)
    when warp is asked for but does not import."""
    if physics not in PHYSICS:
        raise ValueError(f"physics {physics!r}: allowed {PHYSICS}")
    if physics == "jax":
        return "jax"
    if physics == "warp":
        if not warp_available():
            raise ImportError(MISSING_WARP)
        return "warp"
    import jax
    dev = jax.devices()[0] if device is None else device
    return "warp" if dev.platform == "gpu" and warp_available() else "jax"


def notice(impl: str, device=None) -> str:
    """The one-line notice of which physics runs (printed by the entry points)."""
    import jax
    dev = jax.devices()[0] if device is None else device
    what = "MuJoCo Warp" if impl == "warp" else "MJX (JAX)"
    return f"physics: {impl} ({what}) on {dev.platform} ({dev.device_kind})"


def announce(impl: str, device=None, stream=None) -> None:
    print(notice(impl, device), file=sys.stderr if stream is None else stream, flush=True)


def put_model_warp(mj_model, device=None, contacts_per_world=None):
    """``mjx.put_model(mj_model, impl='warp')`` that runs without ``JAX_ENABLE_X64``
    (Python-int fields of the Warp model beyond int32 held as ``numpy.int64``, see the
    module doc) and without the solver-iteration print.

    A contact sensor matches at most ``contacts_per_world`` contacts (default: the
    scene's, :func:`buffer_sizes`; mujoco_warp's default is 64): its per-world match
    buffers are that long, and a world with more matches sets the ``CONTACT_MATCH``
    overflow bit, which :func:`buffer_overflow_bits` reports."""
    import dataclasses

    from mujoco import mjx

    kw = {} if device is None else {"device": device}
    mx = mjx.put_model(mj_model, impl="warp", **kw)
    impl = mx._impl
    big = {}
    for f in dataclasses.fields(impl):
        v = getattr(impl, f.name)
        if isinstance(v, int) and not isinstance(v, bool) and not -_INT32 <= v < _INT32:
            big[f.name] = np.int64(v)
    if big:
        mx = mx.replace(_impl=impl.replace(**big))
    if contacts_per_world is None:
        contacts_per_world = buffer_sizes(mj_model)[0]
    return mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(
        warn_overflow=int(mx.opt._impl.warn_overflow) & ~iteration_overflow_bits(),
        contact_sensor_maxmatch=max(1, int(contacts_per_world)))))


def buffer_overflow_bits() -> int:
    """The bits of mujoco_warp's per-world ``overflow`` mask that mean a full buffer
    (contacts, constraint rows, collision candidates ...): all but the solver's
    iteration limits and a bad acceleration."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType as O
    return int(O.ALL) & ~int(O.ITERATIONS | O.LS_ITERATIONS | O.BADQACC)


def iteration_overflow_bits() -> int:
    """The bits of mujoco_warp's ``overflow`` mask (and of ``opt.warn_overflow``) for the
    solver's and the line search's iteration limits (not buffer overflows: the solver
    runs a fixed ``opt.iterations``, as ``impl='jax'`` does)."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
    return int(OverflowType.ITERATIONS) | int(OverflowType.LS_ITERATIONS)


def buffer_sizes(mj_model) -> tuple[int, int]:
    """(contacts, constraint rows) of one world: MJX's fixed layout for the scene (every
    contact its collision pairs can make; the rows of those contacts and the limits)."""
    from mujoco import mjx

    d = mjx.make_data(mj_model)
    return int(d._impl.contact.dist.shape[0]), int(d._impl.efc_J.shape[0])
