"""``flatrack ros2``: bad input is one line and exit 2, a missing [ros2] extra one line and exit 1.

The running node is tested over the wire in tests/test_ros2_loop.py.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from flatrack.apps.cli import main

ROOT = Path(__file__).resolve().parents[1]
NODE = ROOT / "examples" / "ros2" / "turtlebot3_node.toml"


@pytest.mark.parametrize("args, message", [
    (["missing.toml"], "flatrack: error: missing.toml: file not found"),
    ([str(NODE), "--duration", "0"], "flatrack: error: --duration must be > 0 and at most 3.2e+07 s, got 0"),
    ([str(NODE), "--duration", "nan"], "flatrack: error: --duration must be > 0"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, args, message):
    assert main(["ros2", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(message) and "\n" not in err, err


def test_a_usage_error_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["ros2", str(NODE), "--duration", "soon"])
    assert info.value.code == 2
    assert capsys.readouterr().err == "flatrack ros2: error: argument --duration: invalid float value: 'soon'\n"


def test_a_bad_key_names_the_file_and_the_key(tmp_path, capsys):
    node = tmp_path / "node.toml"
    node.write_text(NODE.read_text().replace('cmd_type = "TwistStamped"', 'cmd_type = "Twist3"')
                    .replace('scenario = "circle.toml"', f'scenario = "{NODE.parent / "circle.toml"}"'))
    assert main(["ros2", str(node)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"flatrack: error: {node}: node.cmd_type: must be one of TwistStamped, Twist; got 'Twist3'")


def test_without_cyclone_dds_it_names_the_extra():
    code = ("import sys; sys.modules['cyclonedds'] = None\n"
            "from flatrack.apps.cli import main\n"
            f"sys.exit(main(['ros2', {str(NODE)!r}, '--duration', '1']))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.strip() == "flatrack ros2: error: flatrack ros2 needs Cyclone DDS: pip install 'flatrack[ros2]'"


def test_help_names_the_node_file_and_the_options(capsys):
    with pytest.raises(SystemExit) as info:
        main(["ros2", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "--duration" in out and "--exit-at-end" in out and "CYCLONEDDS_URI" in out
