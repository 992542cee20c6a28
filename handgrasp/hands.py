"""Hand models: a ``hand.toml`` file plus the URDF it names.

A hand model is a four-finger hand description for precision grasps. The
``hand.toml`` gives

- ``name``, ``description``: identification;
- ``urdf``: either ``"example-robot-data:<path inside its share folder>"`` (the
  URDF is then found at run time inside the installed example-robot-data
  package) or a path, absolute or relative to the TOML file;
- ``root_link``: the URDF root link whose pose in the object frame the IK
  solves for (the palm);
- ``[[fingers]]``: four tables, one per role ``thumb``, ``index``, ``middle``,
  ``ring``, each with ``tip_frame`` (URDF link at the centre of the fingertip
  sphere), ``tip_radius`` [m], ``pad_axis`` (unit vector in the tip frame along
  which the pad faces) and ``joints`` (URDF joint names from palm to tip);
- ``[postures.<name>]``: optional start postures, ``joint name = radians``.

Bundled hands live in the top-level ``robots/<name>/hand.toml`` of the source
tree; an installed handgrasp has them in ``<prefix>/share/handgrasp/robots``.
"""

from __future__ import annotations

import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from handgrasp.exceptions import HandModelError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

__all__ = [
    "FINGER_ROLES",
    "Finger",
    "Hand",
    "HandFileError",
    "HandFileNotFoundError",
    "UnknownHandError",
    "hand_names",
    "load_hand",
]

#: The finger roles every hand model must define, once each.
FINGER_ROLES: tuple[str, ...] = ("thumb", "index", "middle", "ring")

_ERD_PREFIX = "example-robot-data:"


class UnknownHandError(HandModelError):
    """A hand name that is neither bundled nor a path to a ``hand.toml``."""

    def __init__(self, name: str, available: list[str]) -> None:
        self.name = name
        self.available = available
        super().__init__(
            f"unknown hand {name!r}; bundled hands: {', '.join(available)} "
            "(or give a path to a hand.toml file)"
        )


class HandFileNotFoundError(UnknownHandError):
    """A ``--hand`` path (it has a folder or a ``.toml`` suffix) that does not exist."""

    def __init__(self, path: str, available: list[str]) -> None:
        self.name = path
        self.available = available
        HandModelError.__init__(
            self,
            f"hand file not found: {path!r} (no such file or folder); give the path of a "
            f"hand.toml, or a bundled hand: {', '.join(available)}",
        )


def _looks_like_path(text: str) -> bool:
    return "/" in text or "\\" in text or text.lower().endswith(".toml")


class HandFileError(HandModelError):
    """A ``hand.toml`` that is unreadable, misses a field, or names a missing URDF."""

    def __init__(self, path: str, field_name: str, problem: str) -> None:
        self.path = path
        self.field = field_name
        self.problem = problem
        where = f"field {field_name!r} in " if field_name else ""
        super().__init__(f"bad hand model: {where}{path}: {problem}")


@dataclass(frozen=True)
class Finger:
    """One finger of a hand model.

    Attributes
    ----------
    role : str
        One of :data:`FINGER_ROLES`.
    tip_frame : str
        URDF link whose origin is the centre of the fingertip sphere.
    tip_radius : float
        Fingertip sphere radius [m].
    pad_axis : np.ndarray, shape (3,)
        Unit vector in the tip frame along which the pad faces (read-only).
    joints : tuple of str
        URDF joint names of this finger, palm to tip.
    """

    role: str
    tip_frame: str
    tip_radius: float
    pad_axis: np.ndarray
    joints: tuple[str, ...]


@dataclass(frozen=True)
class Hand:
    """A four-finger hand model (immutable).

    Attributes
    ----------
    name : str
        Hand name (``allegro_right``).
    description : str
        One-line description.
    urdf : pathlib.Path
        Absolute path of the URDF file.
    package_dirs : tuple of pathlib.Path
        Folders under which ``package://`` mesh references of the URDF resolve.
    root_link : str
        The palm link, whose pose the IK returns.
    fingers : tuple of Finger
        The four fingers, in the order thumb, index, middle, ring.
    postures : Mapping[str, Mapping[str, float]]
        Named start postures: joint name -> angle [rad].
    joint_limits : Mapping[str, tuple[float, float]]
        Lower and upper limit [rad] of every actuated URDF joint.
    source : pathlib.Path
        The ``hand.toml`` the model was read from.
    """

    name: str
    description: str
    urdf: Path
    package_dirs: tuple[Path, ...]
    root_link: str
    fingers: tuple[Finger, ...]
    postures: Mapping[str, Mapping[str, float]]
    joint_limits: Mapping[str, tuple[float, float]]
    source: Path
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False, hash=False)

    @property
    def roles(self) -> tuple[str, ...]:
        """Finger roles in the order of :attr:`fingers`."""
        return tuple(f.role for f in self.fingers)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Actuated joint names, finger by finger in the order of :attr:`fingers`."""
        return tuple(j for f in self.fingers for j in f.joints)

    @property
    def tip_radius(self) -> float:
        """Largest fingertip sphere radius [m] (all Allegro tips are equal)."""
        return max(f.tip_radius for f in self.fingers)

    def finger(self, role: str) -> Finger:
        """Return the finger with the given role.

        Raises
        ------
        HandModelError
            If no finger has that role.
        """
        for f in self.fingers:
            if f.role == role:
                return f
        raise HandModelError(f"hand {self.name!r} has no finger {role!r}; roles: {self.roles}")

    def posture(self, name: str) -> dict[str, float]:
        """Return a complete start posture: every joint [rad], inside its limits.

        Joints the posture leaves out start at the middle of their range.

        Raises
        ------
        HandModelError
            If the posture is not defined; the message lists the defined ones.
        """
        if name not in self.postures:
            raise HandModelError(
                f"hand {self.name!r} has no posture {name!r}; postures: {sorted(self.postures)}"
            )
        given = self.postures[name]
        out: dict[str, float] = {}
        for joint, (lo, hi) in self.joint_limits.items():
            value = given.get(joint, 0.5 * (lo + hi))
            out[joint] = float(min(max(value, lo), hi))
        return out

    def cached(self, key: str, build: Any) -> Any:
        """Return ``build()`` computed once per hand object (heavy models)."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]


def _robots_dir() -> Path:
    """The folder of the bundled hand models: the source tree's, else the installed one."""
    import sysconfig

    source_tree = Path(__file__).resolve().parent.parent / "robots"
    if source_tree.is_dir():
        return source_tree
    installed = [Path(sysconfig.get_path("data"))]
    user_scheme = f"{os.name}_user"
    if user_scheme in sysconfig.get_scheme_names():
        installed.append(Path(sysconfig.get_path("data", user_scheme)))
    for data in installed:
        if (data / "share" / "handgrasp" / "robots").is_dir():
            return data / "share" / "handgrasp" / "robots"
    return source_tree


def hand_names() -> list[str]:
    """Names of the bundled hand models, sorted."""
    root = _robots_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "hand.toml").is_file())


def example_robot_data_share() -> Path:
    """The ``share/example-robot-data`` folder of the installed package.

    Raises
    ------
    HandModelError
        If example-robot-data is not installed.
    """
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as exc:
        raise HandModelError(
            "the example-robot-data package is not installed; install it with "
            "`pip install example-robot-data`"
        ) from exc
    share = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not share.is_dir():
        raise HandModelError(f"example-robot-data is installed but {share} does not exist")
    return share


def load_hand(name_or_path: str | Path) -> Hand:
    """Load a bundled hand by name, or a user hand from its ``hand.toml``.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A name from :func:`hand_names`, a path to a ``hand.toml`` file, or a
        folder holding one.

    Returns
    -------
    Hand

    Raises
    ------
    UnknownHandError
        For a name that is neither bundled nor an existing path.
    HandFileError
        For an unreadable TOML, a missing or ill-typed field (the message names
        the field and the file), or a URDF that does not exist or does not
        define the frames and joints the TOML names.
    """
    text = str(name_or_path)
    path = Path(text)
    if isinstance(name_or_path, str) and text in hand_names():
        path = _robots_dir() / text / "hand.toml"
    elif path.is_dir() and (path / "hand.toml").is_file():
        path = path / "hand.toml"
    elif not path.is_file():
        if _looks_like_path(text):
            raise HandFileNotFoundError(text, hand_names())
        raise UnknownHandError(text, hand_names())
    return _parse_hand_toml(path.resolve())


def _parse_hand_toml(path: Path) -> Hand:
    src = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise HandFileError(src, "", f"cannot read the file ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise HandFileError(src, "", f"not valid TOML ({exc})") from exc

    name = _get(raw, "name", str, src)
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise HandFileError(src, "description", "must be a string")
    root_link = _get(raw, "root_link", str, src)
    urdf_ref = _get(raw, "urdf", str, src)
    urdf, package_dirs = _resolve_urdf(urdf_ref, path)
    links, joint_limits = _read_urdf(urdf, src)
    if root_link not in links:
        raise HandFileError(src, "root_link", f"{root_link!r} is not a link of {urdf}")

    fingers_raw = raw.get("fingers")
    if not isinstance(fingers_raw, list) or len(fingers_raw) != len(FINGER_ROLES):
        raise HandFileError(
            src, "fingers", f"need exactly {len(FINGER_ROLES)} [[fingers]] tables {FINGER_ROLES}"
        )
    by_role: dict[str, Finger] = {}
    for i, fr in enumerate(fingers_raw):
        where = f"fingers[{i}]"
        if not isinstance(fr, dict):
            raise HandFileError(src, where, "must be a table")
        finger = _parse_finger(fr, where, src, links, joint_limits, urdf)
        if finger.role in by_role:
            raise HandFileError(src, f"{where}.role", f"role {finger.role!r} appears twice")
        by_role[finger.role] = finger

    postures_raw = raw.get("postures", {})
    if not isinstance(postures_raw, dict):
        raise HandFileError(src, "postures", "must be a table of tables")
    postures: dict[str, Mapping[str, float]] = {}
    for pname, table in postures_raw.items():
        if not isinstance(table, dict):
            raise HandFileError(src, f"postures.{pname}", "must be a table joint = radians")
        values: dict[str, float] = {}
        for joint, value in table.items():
            if joint not in joint_limits:
                raise HandFileError(
                    src, f"postures.{pname}.{joint}", f"not an actuated joint of {urdf}"
                )
            if not isinstance(value, int | float) or not np.isfinite(value):
                raise HandFileError(src, f"postures.{pname}.{joint}", "must be a finite number")
            values[joint] = float(value)
        postures[pname] = MappingProxyType(values)
    if not postures:
        postures["middle"] = MappingProxyType({})

    return Hand(
        name=name,
        description=description,
        urdf=urdf,
        package_dirs=package_dirs,
        root_link=root_link,
        fingers=tuple(by_role[r] for r in FINGER_ROLES),
        postures=MappingProxyType(postures),
        joint_limits=MappingProxyType(joint_limits),
        source=path,
    )


def _get(table: dict[str, Any], key: str, kind: type, src: str, where: str = "") -> Any:
    full = f"{where}.{key}" if where else key
    if key not in table:
        raise HandFileError(src, full, "missing")
    value = table[key]
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise HandFileError(src, full, f"must be a number, got {value!r}")
        return float(value)
    if not isinstance(value, kind):
        raise HandFileError(src, full, f"must be a {kind.__name__}, got {value!r}")
    return value


def _parse_finger(
    fr: dict[str, Any],
    where: str,
    src: str,
    links: set[str],
    joint_limits: dict[str, tuple[float, float]],
    urdf: Path,
) -> Finger:
    role = _get(fr, "role", str, src, where)
    if role not in FINGER_ROLES:
        raise HandFileError(src, f"{where}.role", f"{role!r} is not one of {FINGER_ROLES}")
    tip_frame = _get(fr, "tip_frame", str, src, where)
    if tip_frame not in links:
        raise HandFileError(src, f"{where}.tip_frame", f"{tip_frame!r} is not a link of {urdf}")
    radius = _get(fr, "tip_radius", float, src, where)
    if not (np.isfinite(radius) and radius > 0.0):
        raise HandFileError(src, f"{where}.tip_radius", f"must be > 0 [m], got {radius!r}")
    axis_raw = _get(fr, "pad_axis", list, src, where)
    try:
        axis = np.asarray(axis_raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise HandFileError(src, f"{where}.pad_axis", "must be three numbers") from exc
    norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else 0.0
    if axis.shape != (3,) or not np.isfinite(norm) or norm < 1e-9:
        raise HandFileError(
            src, f"{where}.pad_axis", f"must be a non-zero 3-vector, got {axis_raw}"
        )
    axis = axis / norm
    axis.flags.writeable = False
    joints = _get(fr, "joints", list, src, where)
    for j in joints:
        if j not in joint_limits:
            raise HandFileError(
                src, f"{where}.joints", f"{j!r} is not a revolute joint with limits in {urdf}"
            )
    return Finger(role, tip_frame, radius, axis, tuple(joints))


def _resolve_urdf(ref: str, toml_path: Path) -> tuple[Path, tuple[Path, ...]]:
    if ref.startswith(_ERD_PREFIX):
        share = example_robot_data_share()
        urdf = share / ref[len(_ERD_PREFIX) :]
        dirs: tuple[Path, ...] = (share.parent,)
    else:
        urdf = Path(ref)
        if not urdf.is_absolute():
            urdf = toml_path.parent / urdf
        urdf = urdf.resolve()
        dirs = (urdf.parent, urdf.parent.parent, toml_path.parent)
    if not urdf.is_file():
        raise HandFileError(str(toml_path), "urdf", f"URDF not found: {urdf}")
    return urdf, dirs


def _read_urdf(urdf: Path, src: str) -> tuple[set[str], dict[str, tuple[float, float]]]:
    """Link names and limits of revolute joints of a URDF (light XML read)."""
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise HandFileError(src, "urdf", f"cannot parse {urdf} ({exc})") from exc
    links = {el.get("name", "") for el in root.iter("link")}
    limits: dict[str, tuple[float, float]] = {}
    for el in root.iter("joint"):
        if el.get("type") != "revolute":
            continue
        lim = el.find("limit")
        if lim is None:
            continue
        limits[el.get("name", "")] = (float(lim.get("lower", 0)), float(lim.get("upper", 0)))
    return links, limits
