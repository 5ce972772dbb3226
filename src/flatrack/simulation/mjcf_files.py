"""An MJCF model and every file it references, read by flatrack's checked reader, for MuJoCo to compile from memory.

MuJoCo opens the files of a model itself (``<include>``, meshes, textures,
heightfields, skins); a FIFO among them blocks it forever, and a device never
ends. :func:`read_mjcf` reads them all instead, through
:func:`flatrack.safe_files.read_bytes` (regular files within a cap of
:mod:`flatrack.core.limits`), and gives back one XML text and an ``assets``
dictionary for :meth:`mujoco.MjSpec.from_string`, so that MuJoCo opens nothing:

- every ``<include file>`` is replaced by the children of the included file's
  root (as MuJoCo does); a file included twice is refused (as MuJoCo does);
- every attribute ``file*`` (``file``, and a cube texture's ``fileright`` ...
  ``fileback``) is read and renamed to a flat asset name; a mesh, texture,
  heightfield or skin without a ``name`` gets the name MuJoCo would derive from
  its file (the file name less its extension), so references to it still resolve;
- a path resolves as MuJoCo 4 resolves it: an include relative to the model's
  folder; a mesh, heightfield, skin or flexcomp file under ``<compiler meshdir>``,
  a texture under ``texturedir`` (both default to ``assetdir``), relative to the
  model's folder; for an element of an included file whose file is not there,
  relative to the included file's folder (MuJoCo 4.2 finds a heightfield of an
  included file only there; flatrack also accepts it under ``meshdir``);
  ``<compiler>`` folder attributes are then removed;
- a path that resolves (symbolic links followed) outside the model's folder is
  refused, and so are a symbolic link swapped in after the check (the resolved
  path is opened with ``O_NOFOLLOW``), an ``<asset><model file>``, entity
  declarations, text that is not UTF-8, nesting deeper than
  :data:`~flatrack.core.limits.MJCF_MAX_DEPTH`, more than
  :data:`~flatrack.core.limits.MJCF_MAX_FILES` files or more than
  :data:`~flatrack.core.limits.MJCF_MAX_TOTAL_BYTES` in all.

Every refusal is one :class:`MjcfFileError` naming the file and the reason.
"""

from __future__ import annotations

import errno
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from flatrack.core.limits import (MJCF_ASSET_MAX_BYTES, MJCF_MAX_BYTES, MJCF_MAX_DEPTH, MJCF_MAX_FILES,
                                  MJCF_MAX_TOTAL_BYTES, count_text)
from flatrack.errors import FlatrackError, ScenarioError
from flatrack.safe_files import read_bytes

__all__ = ["MjcfSource", "MjcfFileError", "read_mjcf"]

#: The ``<compiler>`` folder attribute each file-bearing element is resolved under (others: the model's folder).
_FOLDER_OF = {"mesh": "meshdir", "hfield": "meshdir", "skin": "meshdir", "flexcomp": "meshdir",
              "texture": "texturedir"}
_FOLDER_ATTRIBUTES = ("assetdir", "meshdir", "texturedir")
#: Elements whose name MuJoCo derives from their ``file`` when they have none.
_NAMED_BY_FILE = ("mesh", "hfield", "skin", "texture")
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


class MjcfFileError(FlatrackError):
    """An MJCF model, or a file it references, that cannot be read safely."""


@dataclass(frozen=True)
class MjcfSource:
    """An MJCF model ready for MuJoCo: the XML text with its includes inlined and the bytes of its files.

    Attributes
    ----------
    xml : str
        The model, includes inlined, every file attribute renamed to a key of ``assets``.
    assets : dict of str to bytes
        The referenced files' bytes by asset name.
    names : dict of str to str
        Asset name -> the path as the model wrote it (to translate MuJoCo's messages back).
    """

    xml: str
    assets: dict
    names: dict

    def explain(self, message: str) -> str:
        """``message`` (from MuJoCo) with the asset names replaced by the paths the model wrote."""
        for key, original in self.names.items():
            message = message.replace(key, original)
        return message


class _Reader:
    """Reads the model's files once each, within the caps, keeping the count and the total size."""

    def __init__(self, model: Path):
        self.model = model
        self.folder = model.parent
        self.real_folder = os.path.realpath(self.folder)
        self.files = 0
        self.total = 0

    def read(self, path: Path, cap: int, what: str, shown: str, *, follow: bool = False) -> bytes:
        self.files += 1
        if self.files > MJCF_MAX_FILES:
            raise MjcfFileError(f"{self.model.name}: more than {count_text(MJCF_MAX_FILES)} files (the model, its "
                                f"includes and the files they reference)")
        try:
            data = read_bytes(path, cap, follow_symlinks=follow, source=shown)
        except ScenarioError as exc:
            raise MjcfFileError(f"{self.model.name}: {what} {exc}" if what else str(exc)) from None
        self.total += len(data)
        if self.total > MJCF_MAX_TOTAL_BYTES:
            raise MjcfFileError(f"{self.model.name}: its files hold more than "
                                f"{MJCF_MAX_TOTAL_BYTES // 2 ** 20} MiB in all")
        return data

    def inside(self, path: Path, what: str, written: str) -> Path:
        """``path`` with every symbolic link resolved, refused unless it lies within the model's folder."""
        try:
            real = os.path.realpath(path, strict=True)
        except OSError as exc:          # a link loop, or a link to nothing
            reason = "a symbolic link loop" if exc.errno == errno.ELOOP else exc.strerror or str(exc)
            raise MjcfFileError(f"{self.model.name}: {what} {path}: cannot read ({reason})") from None
        if os.path.commonpath([real, self.real_folder]) != self.real_folder:
            raise MjcfFileError(f"{self.model.name}: {what} {written!r} resolves to {real}, outside the model's "
                                f"folder {self.real_folder}; flatrack reads only files within it")
        return Path(real)

    def find(self, candidates: list[Path], what: str, written: str) -> Path:
        """The first candidate that exists (as MuJoCo 4 searches), within the model's folder."""
        for path in candidates:
            if os.path.lexists(path):
                return self.inside(path, what, written)
        raise MjcfFileError(f"{self.model.name}: {what} {written!r}: file not found ({candidates[0]})")


def _parse(data: bytes, shown: str) -> ET.Element:
    try:
        text = data.decode("utf-8")       # MuJoCo's XML parser reads UTF-8 only
    except UnicodeDecodeError as exc:
        raise MjcfFileError(f"{shown}: not valid UTF-8 text ({exc.reason} at byte {exc.start})") from None
    if "<!ENTITY" in text:
        # MuJoCo's XML parser expands no entities; a declaration can only be an attack (billion laughs).
        raise MjcfFileError(f"{shown}: XML entity declarations are not allowed in an MJCF model")
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        raise MjcfFileError(f"{shown}: not a valid MJCF model (XML: {exc})") from None
    except (RecursionError, MemoryError):
        raise MjcfFileError(f"{shown}: not a valid MJCF model (nested too deeply)") from None


def _check_depth(root: ET.Element, shown: str) -> None:
    stack = [(root, 1)]
    while stack:
        element, depth = stack.pop()
        if depth > MJCF_MAX_DEPTH:
            raise MjcfFileError(f"{shown}: elements nested more than {MJCF_MAX_DEPTH} deep")
        stack.extend((child, depth + 1) for child in element)


def _includes(tree: ET.Element, top: ET.Element) -> list:
    """``(parent, element)`` of every ``<include>`` in ``tree``; those directly under ``tree`` have ``top`` as parent."""
    return [(top if parent is tree else parent, child) for parent in tree.iter() for child in parent
            if child.tag == "include"]


def _expand_includes(root: ET.Element, reader: _Reader, origin: dict) -> None:
    """Replace every ``<include>`` by its file's children; ``origin`` maps each element to its file's folder.

    Each element is scanned once (an included file's elements when it is spliced in), so a chain of
    includes costs time linear in the model's size.
    """
    included: set[str] = set()
    pending = _includes(root, root)
    while pending:
        parent, element = pending.pop()
        written = element.get("file")
        if not written:
            raise MjcfFileError(f"{reader.model.name}: an <include> without a file")
        here = origin.get(element, reader.folder)
        candidates = [reader.folder / written] if not os.path.isabs(written) else [Path(written)]
        if not os.path.isabs(written) and here != reader.folder:
            candidates.append(here / written)
        real = reader.find(candidates, "include", written)
        if str(real) in included:
            raise MjcfFileError(f"{reader.model.name}: file {written!r} is included twice")
        included.add(str(real))
        sub = _parse(reader.read(real, MJCF_MAX_BYTES, "include", str(real)), written)
        _check_depth(sub, written)
        for node in sub.iter():
            origin[node] = real.parent
        pending.extend(_includes(sub, parent))
        index = list(parent).index(element)
        parent[index:index + 1] = list(sub)


def _folders(root: ET.Element, reader: _Reader) -> dict:
    """``meshdir`` and ``texturedir`` from the ``<compiler>`` elements (the last value of each wins)."""
    given = {}
    for compiler in root.iter("compiler"):
        for attribute in _FOLDER_ATTRIBUTES:
            if attribute in compiler.attrib:
                given[attribute] = compiler.attrib.pop(attribute)
    asset = given.get("assetdir", "")
    return {key: reader.folder / given.get(key, asset) for key in ("meshdir", "texturedir")}


def _asset_key(index: int, written: str) -> str:
    return f"flatrack-{index}-{_UNSAFE.sub('_', PurePosixPath(written.replace(chr(92), '/')).name)}"


def _read_assets(root: ET.Element, reader: _Reader, origin: dict) -> tuple[dict, dict]:
    folders = _folders(root, reader)
    assets, names, keys = {}, {}, {}
    for element in root.iter():
        for attribute in [a for a in element.attrib if a.startswith("file")]:
            written = element.attrib[attribute]
            what = f"<{element.tag} {attribute}>"
            if element.tag == "model":
                raise MjcfFileError(f"{reader.model.name}: {what} {written!r}: an <asset><model> from a file is not "
                                    f"supported (flatrack reads every file of the model itself)")
            if os.path.isabs(written):
                candidates = [Path(written)]
            else:
                folder = folders.get(_FOLDER_OF.get(element.tag, ""), reader.folder)
                candidates = [folder / written] + ([origin[element] / written] if element in origin else [])
            real = reader.find(candidates, what, written)
            if str(real) not in keys:
                keys[str(real)] = key = _asset_key(len(keys), written)
                assets[key] = reader.read(real, MJCF_ASSET_MAX_BYTES, what, str(real))
                names[key] = written
            element.attrib[attribute] = keys[str(real)]
            if attribute == "file" and element.tag in _NAMED_BY_FILE and "name" not in element.attrib:
                stem = PurePosixPath(written.replace("\\", "/")).name
                element.attrib["name"] = stem.rsplit(".", 1)[0] if "." in stem else stem
    return assets, names


def read_mjcf(path: str | Path) -> MjcfSource:
    """The MJCF model at ``path`` and every file it references, read and checked (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The model file; its folder bounds every file the model may reference.

    Raises
    ------
    MjcfFileError
        A file that is missing, not a regular file, over its cap, outside the model's folder,
        included twice, or not XML; too many files, bytes or levels of nesting.
    """
    path = Path(path)
    reader = _Reader(path)
    root = _parse(reader.read(path, MJCF_MAX_BYTES, "", str(path), follow=True), path.name)
    _check_depth(root, path.name)
    origin: dict = {}
    _expand_includes(root, reader, origin)
    _check_depth(root, path.name)
    assets, names = _read_assets(root, reader, origin)
    return MjcfSource(ET.tostring(root, encoding="unicode"), assets, names)
