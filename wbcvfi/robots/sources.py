"""Loading helpers: example-robot-data files, cached URDF loads, SRDF use, model reduction.

example-robot-data (the cmeel wheel) installs its files under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots``; URDF meshes are referenced as
``package://example-robot-data/robots/...``, so the *share* folder is the package directory
handed to Pinocchio.  Set ``WBCVFI_ERD_SHARE`` to use another share folder.
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import site
import sysconfig
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from wbcvfi.errors import UnknownNameError, WbcvfiError

_ERD = "example-robot-data"
_SUFFIX = Path("cmeel.prefix") / "share"


class ModelFileError(WbcvfiError, FileNotFoundError):
    """A model file (URDF/SRDF/mesh folder) could not be found."""


def _candidate_share_dirs() -> Iterable[Path]:
    env = os.environ.get("WBCVFI_ERD_SHARE")
    if env:
        yield Path(env)
    try:
        dist = importlib.metadata.distribution(_ERD)
        yield Path(str(dist.locate_file(_SUFFIX)))
    except importlib.metadata.PackageNotFoundError:
        pass
    roots = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"], *site.getsitepackages()]
    for root in roots:
        yield Path(root) / _SUFFIX
    for prefix in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if prefix:
            yield Path(prefix)


@functools.lru_cache(maxsize=None)
def erd_share_dir() -> Path:
    """The share folder that contains ``example-robot-data/robots`` (package dir for meshes)."""
    tried = []
    for cand in _candidate_share_dirs():
        if (cand / _ERD / "robots").is_dir():
            return cand.resolve()
        tried.append(str(cand))
    raise ModelFileError(f"example-robot-data share folder not found; tried: {', '.join(tried)}")


def erd_file(relative: str) -> Path:
    """Absolute path of ``relative`` inside ``example-robot-data/robots`` (must exist)."""
    path = erd_share_dir() / _ERD / "robots" / relative
    if not path.is_file():
        raise ModelFileError(f"example-robot-data file not found: {path}")
    return path


@functools.lru_cache(maxsize=16)
def _load_urdf_cached(urdf: str, free_flyer: bool) -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    kwargs = {"root_joint": pin.JointModelFreeFlyer()} if free_flyer else {}
    model, collision, visual = pin.buildModelsFromUrdf(urdf, package_dirs=[str(erd_share_dir())], **kwargs)
    return model, collision, visual


def load_urdf(relative: str, *, free_flyer: bool = False) -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    """Load an example-robot-data URDF (cached); returns independent copies of model, collision, visual."""
    model, collision, visual = _load_urdf_cached(str(erd_file(relative)), free_flyer)
    return model.copy(), collision.copy(), visual.copy()


def srdf_configurations(model: pin.Model, srdf: Path) -> dict[str, np.ndarray]:
    """SRDF group states of ``model`` (full model), name -> configuration (nq,)."""
    pin.loadReferenceConfigurations(model, str(srdf), False)
    return {str(item.key()): np.array(item.data(), dtype=float) for item in model.referenceConfigurations}


def joint_ids(model: pin.Model, names: Iterable[str], *, where: str = "") -> list[int]:
    """Indices of joints ``names``; raises :class:`UnknownNameError` for a missing one."""
    ids = []
    for name in names:
        if not model.existJointName(name):
            raise UnknownNameError("joint", name, list(model.names)[1:], where=where)
        ids.append(int(model.getJointId(name)))
    return ids


def restrict_configuration(full: pin.Model, reduced: pin.Model, q_full: np.ndarray) -> np.ndarray:
    """The coordinates of ``q_full`` (of ``full``) belonging to the joints kept in ``reduced``."""
    q = np.zeros(reduced.nq)
    for jr in range(1, reduced.njoints):
        jf = full.joints[full.getJointId(reduced.names[jr])]
        r = reduced.joints[jr]
        q[r.idx_q:r.idx_q + r.nq] = q_full[jf.idx_q:jf.idx_q + jf.nq]
    return q


def reduce_model(
    model: pin.Model,
    geometry_models: Sequence[pin.GeometryModel],
    *,
    keep: Sequence[str] | None = None,
    lock: Sequence[str] | None = None,
    q_ref: np.ndarray,
) -> tuple[pin.Model, list[pin.GeometryModel]]:
    """Lock joints at ``q_ref`` with :func:`pinocchio.buildReducedModel` (geometry reduced too).

    Give either ``keep`` (every other joint, the root included, is locked) or ``lock``.
    """
    if (keep is None) == (lock is None):
        raise ValueError("reduce_model: give exactly one of keep= or lock=")
    if keep is not None:
        kept = set(joint_ids(model, keep, where="reduce_model"))
        locked = [j for j in range(1, model.njoints) if j not in kept]
    else:
        locked = joint_ids(model, lock or (), where="reduce_model")
    reduced, geoms = pin.buildReducedModel(model, list(geometry_models), locked, q_ref)
    return reduced, list(geoms)


def setup_collision_pairs(
    model: pin.Model,
    collision_model: pin.GeometryModel,
    srdf: Path | None = None,
    extra_disabled: Iterable[tuple[str, str]] = (),
) -> None:
    """Activate all pairs of geometries on different joints, minus SRDF and ``extra_disabled`` ones.

    ``extra_disabled`` holds (link, link) pairs, matched on the geometries' parent frame names
    as :func:`pinocchio.removeCollisionPairs` does for the SRDF.
    """
    collision_model.removeAllCollisionPairs()
    collision_model.addAllCollisionPairs()
    if srdf is not None:
        pin.removeCollisionPairs(model, collision_model, str(srdf), False)
    disabled = {frozenset(p) for p in extra_disabled}
    if not disabled:
        return
    objs = collision_model.geometryObjects
    link = [model.frames[g.parentFrame].name for g in objs]
    for pair in list(collision_model.collisionPairs):
        if frozenset((link[pair.first], link[pair.second])) in disabled:
            collision_model.removeCollisionPair(pair)
