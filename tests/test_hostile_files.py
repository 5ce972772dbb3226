"""Hostile files: every file opened is a checked regular file, every output is written safely.

A generated corpus per class (docs/limits.md, "Files" and "Outputs"), with real FIFOs, devices and
symbolic links in temporary folders:

- ``members``: what can stand where a file is expected — a FIFO, a directory, ``/dev/zero``,
  ``/dev/null``, a symbolic link to ``/etc/passwd``, a symbolic-link loop, a link to a FIFO, an
  oversized (sparse) file — put in the place of every file flatrack reads: the checked reader
  itself (following links and not), a file replaced by a link or a FIFO between the check and
  the open, scenario, CSV, sweep and MJCF model files, and each file an MJCF model references
  (``<include>``, mesh, texture, a cube texture's face, heightfield);
- ``mjcf``: MJCF models read by flatrack and compiled by MuJoCo from memory, checked against
  MuJoCo's own file loading (the oracle), and refused models (escaping paths, includes twice,
  entities, deep nesting, too many files);
- ``outputs``: a symbolic link planted under an output's name in ``--out`` (``flatrack run``,
  ``flatrack sweep``), a directory under an output's name, a full disk (``/dev/full``, and a
  file-size limit) — the outside file stays unchanged, the output is a regular file, and an
  operating-system error names its file.

Everything that could block runs under a time limit, so a regression fails instead of hanging the
suite: command lines in a child process (``subprocess`` timeout, and an address-space limit), calls
in this process under SIGALRM (which interrupts a blocking ``open`` or ``read``). The results store's own cases (a FIFO as
``OUT/sweep.json`` or as a run file) are in ``tests/test_hostile_store.py``.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import signal
import stat
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

import flatrack
from flatrack import safe_files
from flatrack.core import limits
from flatrack.errors import ScenarioError
from test_mujoco_scenarios import OWN as OWN_PLANT
from test_mujoco_scenarios import ROBOT_XML as PLAIN_ROBOT_XML

mujoco = pytest.importorskip("mujoco")

from flatrack.simulation import mjcf_files  # noqa: E402
from flatrack.simulation.mjcf_files import MjcfFileError, read_mjcf  # noqa: E402
from flatrack.simulation.mujoco_plant import MujocoModelError, compile_model  # noqa: E402

SRC = Path(flatrack.__file__).resolve().parents[1]
TIME_LIMIT_S = 20
MEMORY_LIMIT = 4 << 30  # bytes of address space per child (MuJoCo and a sweep's imports fit in it)

#: Member -> the words its refusal must contain when links are followed (the path as given).
MEMBERS = {
    "fifo": "FIFO",
    "directory": "directory",
    "dev_zero": "character device",
    "dev_null": "character device",
    "link_to_fifo": "FIFO",
    "symlink_loop": "symbolic link loop",
    "oversized": "larger than",
}


def plant(path: Path, member: str, cap: int = 1024) -> None:
    """Put ``member`` at ``path`` (``oversized``: a sparse file of ``cap + 1`` bytes)."""
    if member == "fifo":
        os.mkfifo(path)
    elif member == "directory":
        path.mkdir()
    elif member == "dev_zero":
        path.symlink_to("/dev/zero")
    elif member == "dev_null":
        path.symlink_to("/dev/null")
    elif member == "link_to_fifo":
        os.mkfifo(path.with_name(path.name + ".pipe"))
        path.symlink_to(path.name + ".pipe")
    elif member == "symlink_loop":
        path.symlink_to(path.name + ".loop")
        path.with_name(path.name + ".loop").symlink_to(path.name)
    elif member == "passwd":
        path.symlink_to("/etc/passwd")
    elif member == "oversized":
        with open(path, "wb") as fh:
            fh.truncate(cap + 1)
    else:
        raise ValueError(member)


@contextlib.contextmanager
def time_limit(seconds: int = TIME_LIMIT_S):
    """Fail (instead of hanging) when the block blocks: SIGALRM interrupts a blocking open or read."""
    def expire(signum, frame):
        raise TimeoutError(f"more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC)] + [p for p in [env.get("PYTHONPATH")] if p])
    env["MPLBACKEND"] = "Agg"
    return env


#: Runs every argv (JSON on stdin) through flatrack.apps.cli.main in one process; prints the results.
DRIVER = r"""
import contextlib, io, json, sys, traceback
from flatrack.apps import cli
results = []
for argv in json.load(sys.stdin):
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main(argv)
        problem = None
    except BaseException:
        rc, problem = None, traceback.format_exc()
    results.append({"rc": rc, "stdout": out.getvalue(), "stderr": err.getvalue(), "problem": problem})
print(json.dumps(results))
"""


def _limit_memory() -> None:  # preexec_fn of every child: an address-space limit
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def run_cli_cases(argvs: list, cwd: Path, per_case_s: float = TIME_LIMIT_S) -> list[dict]:
    """Every argv through the command line in one child process, under one time limit for all and a
    memory limit (a file read without its cap, ``/dev/zero``, would exhaust it)."""
    proc = subprocess.run([sys.executable, "-c", DRIVER], input=json.dumps(argvs), capture_output=True, text=True,
                          env=_env(), cwd=cwd, timeout=per_case_s * len(argvs) + 30, preexec_fn=_limit_memory)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


def assert_one_line(result: dict, *words: str, rc: int = 2) -> str:
    label = json.dumps(result)[:2000]
    assert result["problem"] is None, label
    assert "Traceback" not in result["stderr"], label
    assert result["rc"] == rc, label
    lines = result["stderr"].splitlines()
    assert len(lines) == 1 and lines[0].startswith("flatrack: error: "), label
    for word in words:
        assert word in lines[0], f"missing {word!r}: {label}"
    return lines[0]


# ----------------------------------------------------------------------------- the checked reader

@pytest.mark.parametrize("member", sorted(MEMBERS))
@pytest.mark.parametrize("follow", [True, False], ids=["following", "not-following"])
def test_the_reader_refuses_each_member_naming_path_and_kind(tmp_path, member, follow):
    path = tmp_path / "input.toml"
    plant(path, member)
    words = MEMBERS[member]
    if not follow and member in ("dev_zero", "dev_null", "link_to_fifo", "symlink_loop"):
        words = "a symbolic link, not a regular file"     # the link itself is refused, unopened
    with time_limit(), pytest.raises(ScenarioError) as err:
        safe_files.read_bytes(path, 1024, follow_symlinks=follow)
    assert str(err.value).startswith(f"{path}: ") and words in str(err.value), str(err.value)


def test_a_link_to_a_regular_file_is_read_when_following_and_refused_when_not(tmp_path):
    path = tmp_path / "passwd.toml"
    plant(path, "passwd")
    assert safe_files.read_bytes(path, 1 << 20) == Path("/etc/passwd").read_bytes()
    with pytest.raises(ScenarioError, match="a symbolic link, not a regular file"):
        safe_files.read_bytes(path, 1 << 20, follow_symlinks=False)


@pytest.mark.parametrize("swap", ["symlink_to_fifo", "fifo", "directory"])
@pytest.mark.parametrize("follow", [True, False], ids=["following", "not-following"])
def test_a_file_replaced_between_the_check_and_the_open_is_refused(tmp_path, monkeypatch, swap, follow):
    """The file is a regular one when it is ``stat``-ed and something else when it is opened."""
    path = tmp_path / "run.parquet"
    path.write_bytes(b"x" * 10)
    real_stat = os.stat

    def stat_then_swap(p, *args, **kwargs):
        info = real_stat(p, *args, **kwargs)
        if Path(p) == path and stat.S_ISREG(os.lstat(path).st_mode):
            path.unlink()
            if swap == "fifo":
                os.mkfifo(path)
            elif swap == "directory":
                path.mkdir()
            else:
                os.mkfifo(tmp_path / "pipe")
                path.symlink_to("pipe")
        return info

    monkeypatch.setattr(safe_files.os, "stat", stat_then_swap)
    with time_limit(), pytest.raises(ScenarioError) as err:
        safe_files.read_bytes(path, 1024, follow_symlinks=follow)
    text = str(err.value)
    if swap == "symlink_to_fifo" and not follow:
        assert "symbolic link" in text, text                      # O_NOFOLLOW
    elif swap == "directory":
        assert "directory" in text or "Is a directory" in text, text
    else:
        assert "FIFO" in text, text


def test_a_file_that_grows_past_the_cap_after_the_check_is_refused(tmp_path, monkeypatch):
    path = tmp_path / "grows.csv"
    path.write_bytes(b"x" * 100)
    real_fstat = os.fstat

    def fstat_then_grow(fd):
        info = real_fstat(fd)
        with open(path, "ab") as fh:
            fh.write(b"y" * 100)
        return info

    monkeypatch.setattr(safe_files.os, "fstat", fstat_then_grow)
    with pytest.raises(ScenarioError, match="larger than"):
        safe_files.read_bytes(path, 150)


# ----------------------------------------------------------------------------- MJCF models and their files

#: The plain robot of the MuJoCo scenario tests, with an include (which includes again), meshes,
#: textures and a heightfield added.
ROBOT_XML = PLAIN_ROBOT_XML.format(
    base_joint="freejoint", joint_type="hinge", left_kind="velocity", left_gain='kv="0.5"',
    option='timestep="0.001" integrator="implicitfast"').replace(
    "<mujoco>", """<mujoco>
  <compiler COMPILER/>
  <asset>
    <include file="parts/assets.xml"/>
    <material name="skin" texture="skin"/>
    <hfield name="ground" file="ground.bin" size="1 1 0.1 0.01"/>
  </asset>""", 1).replace(
    '<geom type="box" size="0.1 0.08 0.03" pos="-0.05 0 0.03" mass="2"/>',
    '<geom type="box" size="0.1 0.08 0.03" pos="-0.05 0 0.03" mass="2" material="skin"/>\n'
    '      <geom type="mesh" mesh="tet" contype="0" conaffinity="0" mass="0"/>').replace(
    "<worldbody>", '<worldbody>\n    <geom type="hfield" hfield="ground" pos="5 5 -0.01"/>', 1)

ASSETS_XML = """<mujoco>
  <mesh file="tet.obj"/>
  <mesh name="tet_copy" file="tet.obj" scale="2 2 2"/>
  <texture name="skin" type="2d" file="skin.png"/>
  <texture name="sky" type="cube" fileright="face.png" fileleft="face.png" fileup="face.png"
           filedown="face.png" filefront="face.png" fileback="face.png"/>
  <include file="more.xml"/>
</mujoco>
"""

#: Found in the including file's folder (parts/), where MuJoCo 4 looks when the model's folder has none.
#: (A heightfield of an included file is found there only: MuJoCo 4.2 does not look under meshdir for it,
#: so the test model names its heightfield in the main file.)
MORE_XML = """<mujoco><mesh name="small" file="small.obj"/></mujoco>"""

TET_OBJ = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"

SCENARIO = """name = "own robot"
[trajectory]
kind = "circle"
center = [0.0, 0.4]
radius = 0.4
speed = 0.1
phase = -1.5707963267948966
[robot]
initial = { x = 0.0, y = 0.0, theta = 0.0, u = 0.1 }
wheel_radius = 0.04
track_width = 0.2
[controller]
a = 1.0
[simulation]
duration = 0.2
rate_hz = 50.0
[plant]
""" + OWN_PLANT


def png(width: int, height: int, seed: int) -> bytes:
    """A valid RGB PNG of random pixels, written with zlib (no imaging library)."""
    pixels = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    raw = b"".join(b"\x00" + row.tobytes() for row in pixels)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def hfield_bin(rows: int, cols: int) -> bytes:
    """MuJoCo's binary heightfield: int32 rows, int32 cols, float32 heights (row-major)."""
    heights = np.linspace(0.0, 1.0, rows * cols, dtype=np.float32)
    return struct.pack("<ii", rows, cols) + heights.tobytes()


#: Where each file of the model lives (relative to its folder) for a layout of <compiler> folders.
LAYOUTS = {
    "folders": ('meshdir="meshes" texturedir="textures"',
                {"mesh": "meshes", "texture": "textures", "hfield": "meshes"}),
    "assetdir": ('assetdir="assets"', {"mesh": "assets", "texture": "assets", "hfield": "assets"}),
    "flat": ("", {"mesh": "", "texture": "", "hfield": ""}),
}


def write_model(folder: Path, layout: str = "folders") -> Path:
    """The test robot with an include (which includes again), two meshes, two textures and a heightfield."""
    compiler, where = LAYOUTS[layout]
    for sub in {"parts", *where.values()}:
        (folder / sub).mkdir(parents=True, exist_ok=True)
    (folder / "robot.xml").write_text(ROBOT_XML.replace("COMPILER", compiler))
    (folder / "parts" / "assets.xml").write_text(ASSETS_XML)
    (folder / "parts" / "more.xml").write_text(MORE_XML)
    (folder / where["mesh"] / "tet.obj").write_text(TET_OBJ)
    (folder / "parts" / "small.obj").write_text(TET_OBJ.replace("0.1", "0.05"))
    (folder / where["texture"] / "skin.png").write_bytes(png(8, 8, 1))
    (folder / where["texture"] / "face.png").write_bytes(png(4, 4, 2))
    (folder / where["hfield"] / "ground.bin").write_bytes(hfield_bin(5, 7))
    (folder / "scenario.toml").write_text(SCENARIO)
    return folder / "robot.xml"


#: Where each referenced file is in the "folders" layout: the place a member replaces it.
REFERENCES = {
    "include": "parts/assets.xml",
    "nested_include": "parts/more.xml",
    "mesh": "meshes/tet.obj",
    "mesh_found_by_fallback": "parts/small.obj",
    "texture": "textures/skin.png",
    "cube_face": "textures/face.png",
    "hfield": "meshes/ground.bin",
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_a_model_read_by_flatrack_compiles_as_mujoco_loads_it_from_files(tmp_path, layout):
    """Oracle: MuJoCo's own file loading of the same folder (includes, meshdir/texturedir/assetdir, the
    fallback to the including file's folder, names derived from file names)."""
    path = write_model(tmp_path, layout)
    expected = mujoco.MjModel.from_xml_path(str(path))
    source = read_mjcf(path)
    got = mujoco.MjModel.from_xml_string(source.xml, assets=source.assets)
    for count in ("nmesh", "ntex", "nhfield", "nbody", "ngeom", "nu", "nmat"):
        assert getattr(got, count) == getattr(expected, count), count
    for kind, n in ((mujoco.mjtObj.mjOBJ_MESH, got.nmesh), (mujoco.mjtObj.mjOBJ_TEXTURE, got.ntex),
                    (mujoco.mjtObj.mjOBJ_HFIELD, got.nhfield)):
        assert [mujoco.mj_id2name(got, kind, i) for i in range(n)] == \
               [mujoco.mj_id2name(expected, kind, i) for i in range(n)]
    # The same bytes were read: the compiled data are identical (same compiler, same input).
    for field in ("mesh_vert", "tex_data", "hfield_data", "body_mass", "geom_size"):
        np.testing.assert_array_equal(getattr(got, field), getattr(expected, field), err_msg=field)


@pytest.mark.parametrize("moved", ["meshes/tet.obj", "meshes/ground.bin", "textures/skin.png", "parts/small.obj"])
def test_a_file_where_mujoco_would_not_look_is_not_found_either(tmp_path, moved):
    """Oracle: MuJoCo's own loading refuses the same folder (a file moved to the model's folder, outside
    ``meshdir``/``texturedir`` and outside the including file's folder)."""
    path = write_model(tmp_path)
    (tmp_path / moved).rename(tmp_path / Path(moved).name)
    with pytest.raises(ValueError):
        mujoco.MjModel.from_xml_path(str(path))
    with pytest.raises(MjcfFileError, match="file not found"):
        read_mjcf(path)


def test_mujoco_opens_no_file_of_the_model(tmp_path):
    """Once read, the model compiles with its folder gone: MuJoCo has nothing to open."""
    path = write_model(tmp_path / "robot")
    source = read_mjcf(path)
    for p in sorted((tmp_path / "robot").rglob("*"), reverse=True):
        p.rmdir() if p.is_dir() else p.unlink()
    model = mujoco.MjSpec.from_string(source.xml, assets=source.assets).compile()
    assert (model.nmesh, model.ntex, model.nhfield) == (3, 2, 1)
    assert not set(source.assets) & {"tet.obj", "skin.png"}       # flat names of flatrack's own making


@pytest.mark.parametrize("member", sorted(MEMBERS))
@pytest.mark.parametrize("where", sorted(REFERENCES))
def test_each_member_in_place_of_each_referenced_file_is_refused(tmp_path, where, member):
    path = write_model(tmp_path)
    target = tmp_path / REFERENCES[where]
    target.unlink()
    cap = limits.MJCF_MAX_BYTES if where.endswith("include") else limits.MJCF_ASSET_MAX_BYTES
    plant(target, member, cap)
    words = MEMBERS[member]
    if member in ("dev_zero", "dev_null"):
        words = "outside the model's folder"       # the link resolves to /dev: refused before any open
    if member == "symlink_loop":
        words = "symbolic link loop"
    with time_limit(), pytest.raises(MujocoModelError) as err:
        compile_model(path)
    assert err.value.key == "model" and words in str(err.value), str(err.value)
    if member not in ("dev_zero", "dev_null", "symlink_loop"):
        assert target.name in str(err.value), str(err.value)


@pytest.mark.parametrize("text,words", [
    ('<include file="../outside.xml"/>', "outside the model's folder"),
    ('<include file="/etc/passwd"/>', "outside the model's folder"),
    ('<asset><mesh file="../../../../../../etc/passwd"/></asset>', "outside the model's folder"),
    ('<asset><mesh file="link.obj"/></asset>', "outside the model's folder"),        # a link out of the folder
    ('<asset><texture type="2d" file="/dev/zero"/></asset>', "outside the model's folder"),
    ('<include file="twice.xml"/><include file="twice.xml"/>', "included twice"),
    ('<include file="self.xml"/>', "included twice"),                               # includes itself again
    ('<include/>', "without a file"),
    ('<asset><model name="m" file="twice.xml"/></asset>', "not supported"),
    ('<asset><mesh file="absent.obj"/></asset>', "file not found"),
])
def test_model_references_that_are_refused(tmp_path, text, words):
    folder = tmp_path / "model"
    folder.mkdir()
    (tmp_path / "outside.xml").write_text("<mujoco/>")
    (tmp_path / "outside.obj").write_text(TET_OBJ)
    (folder / "link.obj").symlink_to(tmp_path / "outside.obj")
    (folder / "twice.xml").write_text("<mujoco/>")
    (folder / "self.xml").write_text('<mujoco><include file="self.xml"/></mujoco>')
    path = folder / "robot.xml"
    path.write_text(f"<mujoco>{text}<worldbody/></mujoco>")
    with time_limit(), pytest.raises(MjcfFileError, match=words):
        read_mjcf(path)


@pytest.mark.parametrize("text,words", [
    ('<!DOCTYPE m [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><mujoco>&b;</mujoco>',
     "entity declarations"),
    ("<mujoco>" + "<body>" * 100_000 + "</body>" * 100_000 + "</mujoco>", "nested more than"),
    ("<mujoco><worldbody>" + "<body>" * (limits.MJCF_MAX_DEPTH + 1) + "</body>" * (limits.MJCF_MAX_DEPTH + 1)
     + "</worldbody></mujoco>", "nested more than"),
    ("<mujoco><worldbody>", "not a valid MJCF model"),
    ("\xff\xfe<mujoco/>", "not valid UTF-8"),
])
def test_model_texts_that_are_refused_before_mujoco_sees_them(tmp_path, text, words):
    path = tmp_path / "robot.xml"
    path.write_bytes(text.encode("latin-1") if text.startswith("\xff") else text.encode())
    with time_limit(), pytest.raises(MjcfFileError, match=words):
        read_mjcf(path)


def test_file_count_and_total_size_are_capped(tmp_path, monkeypatch):
    path = write_model(tmp_path)
    read_mjcf(path)                                                  # 10 files, about 1 kB: accepted
    monkeypatch.setattr(mjcf_files, "MJCF_MAX_FILES", 5)
    with pytest.raises(MjcfFileError, match="more than 5 files"):
        read_mjcf(path)
    monkeypatch.setattr(mjcf_files, "MJCF_MAX_FILES", 1000)
    monkeypatch.setattr(mjcf_files, "MJCF_MAX_TOTAL_BYTES", 2000)
    with pytest.raises(MjcfFileError, match="in all"):
        read_mjcf(path)


def test_mjcf_members_through_the_command_line(tmp_path):
    """``flatrack run`` on a scenario whose MJCF includes, or uses as a mesh, a FIFO (and other members):
    one line naming the file, exit 2, no hang; the intact model runs."""
    cases, expect = [], []
    for where in ("include", "mesh", "texture", "hfield"):
        for member in ("fifo", "directory", "link_to_fifo", "oversized"):
            folder = tmp_path / f"{where}-{member}"
            write_model(folder)
            target = folder / REFERENCES[where]
            target.unlink()
            plant(target, member, limits.MJCF_MAX_BYTES if where == "include" else limits.MJCF_ASSET_MAX_BYTES)
            cases.append(["run", str(folder / "scenario.toml"), "--out", str(folder / "out"), "--no-plots", "-q"])
            expect.append(("plant.model", target.name, MEMBERS[member]))
    for member in ("fifo", "dev_zero", "directory", "symlink_loop"):    # the model path itself
        folder = tmp_path / f"model-{member}"
        write_model(folder)
        (folder / "robot.xml").unlink()
        plant(folder / "robot.xml", member)
        cases.append(["run", str(folder / "scenario.toml"), "--out", str(folder / "out"), "--no-plots", "-q"])
        expect.append(("plant.model", "robot.xml", MEMBERS[member]))
    good = tmp_path / "good"
    write_model(good)
    cases.append(["run", str(good / "scenario.toml"), "--out", str(good / "out"), "--no-plots", "-q"])
    results = run_cli_cases(cases, tmp_path)
    for result, words in zip(results, expect):
        line = assert_one_line(result, *words)
        assert "file not found" not in line, line
    assert results[-1]["rc"] == 0 and results[-1]["stderr"] == "", results[-1]
    assert (good / "out" / "metrics.json").is_file()


# ----------------------------------------------------------------------------- input files through the CLI

CIRCLE = """name = "c"
[trajectory]
kind = "{kind}"
{trajectory}
[robot]
initial = {{ x = 0.1, y = 0.1, theta = 0.5, u = 0.5 }}
preset = "paper_cases"
[controller]
a = 1.2
[simulation]
duration = 1.0
"""


def test_input_members_through_the_command_line(tmp_path):
    """Scenario, CSV reference and sweep files replaced by each member: one line naming file and kind."""
    cases, expect = [], []
    for member in ("fifo", "directory", "dev_zero", "dev_null", "symlink_loop", "oversized"):
        folder = tmp_path / member
        folder.mkdir()
        plant(folder / "scenario.toml", member, limits.TOML_MAX_BYTES)
        cases.append(["run", str(folder / "scenario.toml"), "--out", str(folder / "o1"), "--no-plots", "-q"])
        expect.append(("scenario.toml", MEMBERS[member]))
        (folder / "csv.toml").write_text(CIRCLE.format(kind="csv", trajectory='file = "ref.csv"'))
        plant(folder / "ref.csv", member, limits.CSV_MAX_BYTES)
        cases.append(["run", str(folder / "csv.toml"), "--out", str(folder / "o2"), "--no-plots", "-q"])
        expect.append(("trajectory.file", "ref.csv", MEMBERS[member]))
        plant(folder / "sweep.toml", member, limits.TOML_MAX_BYTES)
        cases.append(["sweep", str(folder / "sweep.toml"), "--out", str(folder / "o3"), "--workers", "1"])
        expect.append(("sweep.toml", MEMBERS[member]))
    for result, words in zip(run_cli_cases(cases, tmp_path), expect):
        assert_one_line(result, *words)


# ----------------------------------------------------------------------------- outputs

RUN_SCENARIO = CIRCLE.format(kind="circle", trajectory="center = [0.0, 1.0]\nradius = 1.0\nspeed = 0.5")

SWEEP = """[sweep]
name = "s"
scenario = "base.toml"
seeds = 1
[parameters]
"controller.a" = [1.0, 2.0]
"""


def test_atomic_output_replaces_a_symlink_and_never_follows_it(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("keep me")
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").symlink_to(outside)
    (out / "dangling.csv").symlink_to(tmp_path / "would_be_created.csv")
    safe_files.write_text(out / "metrics.json", "{}\n")
    safe_files.write_bytes(out / "dangling.csv", b"t,x,y\n")
    assert outside.read_text() == "keep me" and not (tmp_path / "would_be_created.csv").exists()
    for name in ("metrics.json", "dangling.csv"):
        assert stat.S_ISREG(os.lstat(out / name).st_mode)
    assert [p.name for p in out.iterdir() if p.name.startswith(".tmp-")] == []


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "summary.md"
    path.write_text("old")
    with pytest.raises(RuntimeError), safe_files.atomic_output(path, "w") as fh:
        fh.write("half of the new")
        raise RuntimeError("interrupted")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.md"]


def test_outputs_have_the_permissions_of_a_plain_write(tmp_path):
    umask = os.umask(0o022)
    try:
        safe_files.write_text(tmp_path / "a.json", "{}")
        with open(tmp_path / "b.json", "w") as fh:
            fh.write("{}")
    finally:
        os.umask(umask)
    assert stat.S_IMODE(os.stat(tmp_path / "a.json").st_mode) == stat.S_IMODE(os.stat(tmp_path / "b.json").st_mode)


def _plant_links(out: Path, names, outside: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        (out / name).symlink_to(outside)


def test_planted_symlinks_in_out_are_replaced_not_followed(tmp_path):
    """``flatrack run`` and ``flatrack sweep`` with links named like their outputs pointing outside ``--out``."""
    outside = tmp_path / "precious.txt"
    outside.write_text("precious\n")
    (tmp_path / "base.toml").write_text(RUN_SCENARIO)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    run_names = ("metrics.json", "trajectory.csv", "path.png", "error.png", "speed_heading.png")
    sweep_names = ("sweep.json", "summary.md", "results.parquet", "summary_controller_a.png")
    _plant_links(tmp_path / "run", run_names, outside)
    _plant_links(tmp_path / "sweep", sweep_names, outside)
    results = run_cli_cases([["run", "base.toml", "--out", "run", "-q"],
                             ["sweep", "sweep.toml", "--out", "sweep", "--workers", "1"]], tmp_path)
    for result in results:
        assert result["problem"] is None and result["rc"] == 0, result
    assert outside.read_text() == "precious\n"
    for folder, names in (("run", run_names), ("sweep", sweep_names)):
        for name in names:
            info = os.lstat(tmp_path / folder / name)
            assert stat.S_ISREG(info.st_mode) and info.st_size > 0, (folder, name)
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["scenario"] == "c"


def test_a_symlink_in_place_of_a_folder_flatrack_makes_is_refused(tmp_path):
    """``OUT/runs -> elsewhere``: the sweep's run files would land outside ``--out``; one line instead."""
    (tmp_path / "base.toml").write_text(RUN_SCENARIO)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "runs").symlink_to(elsewhere)
    [result] = run_cli_cases([["sweep", "sweep.toml", "--out", "out", "--workers", "1"]], tmp_path)
    assert_one_line(result, "cannot write out/runs: a symbolic link, not a directory", rc=1)
    assert list(elsewhere.iterdir()) == []


def test_a_directory_under_an_outputs_name_is_one_line_naming_it(tmp_path):
    (tmp_path / "base.toml").write_text(RUN_SCENARIO)
    (tmp_path / "out" / "metrics.json").mkdir(parents=True)
    [result] = run_cli_cases([["run", "base.toml", "--out", "out", "--no-plots", "-q"]], tmp_path)
    assert_one_line(result, "cannot write out/metrics.json: Is a directory", rc=1)


def test_a_full_disk_names_the_file(tmp_path, monkeypatch, capsys):
    """Every write of an output goes to ``/dev/full`` (the kernel answers ENOSPC): the line names the file."""
    from flatrack.apps import cli

    (tmp_path / "base.toml").write_text(RUN_SCENARIO)
    out = tmp_path / "out"
    real_fdopen = os.fdopen

    def full_disk(fd, mode="r", *args, **kwargs):
        if "w" in mode:
            os.close(fd)
            return open("/dev/full", mode, *args, **kwargs)
        return real_fdopen(fd, mode, *args, **kwargs)

    monkeypatch.setattr(safe_files.os, "fdopen", full_disk)
    rc = cli.main(["run", str(tmp_path / "base.toml"), "--out", str(out), "--no-plots", "-q"])
    err = capsys.readouterr().err
    assert rc == 1 and err == f"flatrack: error: cannot write {out / 'metrics.json'}: No space left on device\n", err
    assert not (out / "metrics.json").exists() and [p for p in out.iterdir() if p.name.startswith(".tmp-")] == []


def test_a_file_size_limit_names_the_file(tmp_path):
    """A real write failure from the kernel (RLIMIT_FSIZE: EFBIG) in the middle of ``trajectory.csv``."""
    (tmp_path / "base.toml").write_text(RUN_SCENARIO.replace("duration = 1.0", "duration = 20.0"))

    def limit_file_size():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)     # the write fails with EFBIG instead of a signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    proc = subprocess.run([sys.executable, "-m", "flatrack.apps.cli", "run", "base.toml", "--out", "out",
                           "--no-plots", "-q"], capture_output=True, text=True, env=_env(), cwd=tmp_path,
                          preexec_fn=limit_file_size, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr == "flatrack: error: cannot write out/trajectory.csv: File too large\n", proc.stderr
    assert (tmp_path / "out" / "metrics.json").is_file() and not (tmp_path / "out" / "trajectory.csv").exists()


@pytest.mark.parametrize("exc,text", [
    (safe_files.OutputError(28, "No space left on device", "OUT/sweep.json"),
     "cannot write OUT/sweep.json: No space left on device"),
    (PermissionError(13, "Permission denied", "in.toml"), "in.toml: Permission denied"),
    (OSError(18, "Invalid cross-device link", "a", None, "b"), "a -> b: Invalid cross-device link"),
    (OSError(28, "No space left on device"), "No space left on device"),
    (OSError("socket closed"), "socket closed"),
])
def test_os_error_lines_name_the_file_and_never_start_with_a_colon(exc, text):
    from flatrack.apps.cli_common import os_error_text

    assert os_error_text(exc) == text


def test_every_output_goes_through_the_one_writer():
    """No module writes a file by itself: ``open(..., "w")``, ``write_text``, ``savefig(path)``,
    ``to_parquet(path)`` and ``os.replace`` appear only in :mod:`flatrack.safe_files` (the store
    moves damaged files aside with ``os.replace``, which writes nothing)."""
    import re

    patterns = re.compile(r"\.write_text\(|\.write_bytes\(|(?<![\w.])open\([^)]*['\"][wax]b?['\"]|\.open\(['\"][wax]"
                          r"|savefig\((?!fh|io\.BytesIO)|\.to_parquet\((?!fh)|pq\.write_table\((?!table, fh)"
                          r"|np\.savez\((?!fh)|os\.replace\(")
    found = []
    for path in sorted((SRC / "flatrack").rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel == "flatrack/safe_files.py":
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            match = patterns.search(line)
            # The store moves a damaged run file aside with os.replace: a rename, nothing written.
            if match and not (rel == "flatrack/apps/sweep/store.py" and match.group(0) == "os.replace("):
                found.append(f"{rel}:{number}: {line.strip()}")
    assert found == [], "\n".join(found)


def test_the_reader_is_the_only_opener_of_input_files():
    """``read_text()``/``read_bytes()`` of pathlib, ``pd.read_parquet(path)``, ``np.load(path)`` and
    ``MjSpec.from_file`` appear nowhere: inputs go through :mod:`flatrack.safe_files`."""
    import re

    patterns = re.compile(r"\)\.read_text\(|\bpath\.read_text\(|\.read_bytes\(\)|read_parquet\((?!fh)"
                          r"|np\.load\((?!fh)|from_file\(|from_xml_path\(")
    found = []
    for path in sorted((SRC / "flatrack").rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if patterns.search(line) and rel != "flatrack/cpus.py":    # /proc/cpuinfo: a kernel file
                found.append(f"{rel}:{number}: {line.strip()}")
    assert found == [], "\n".join(found)


def test_corpus_has_several_members_per_class():
    assert len(MEMBERS) >= 7 and len(REFERENCES) >= 7 and len(LAYOUTS) >= 3
