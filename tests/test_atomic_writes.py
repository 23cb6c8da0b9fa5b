"""Files that several processes write at once stay whole: study files and flow states."""

import json
import subprocess
import sys

import pytest

from sb3_convection.file_utils import write_atomically
from sb3_convection.physics import RBCConfig
from sb3_convection.physics.state import FlowState

# each writer is a loop body run for a second by two processes at once, with `path`, `name` and `i` bound
WRITERS = {
    # two studies started together in one folder (`--only` each) both write study.json
    "study file": (
        "from sb3_convection.experiments.study import _write_json\n"
        "def write(path, name, i): _write_json(path, {'writer': name, 'i': i, 'pad': 'x' * 20000})\n"
    ),
    # two environments spinning up one uncached baseline both save it to the cache
    "flow state": (
        "from sb3_convection.physics import RBCConfig\n"
        "from sb3_convection.physics.state import FlowState\n"
        "config = RBCConfig(nx=48, ny=32)\n"
        "def write(path, name, i):\n"
        "    state = FlowState.from_fields(config, batch_size=4)\n"
        "    state.time.fill_('ab'.index(name))\n"
        "    state.save(path, config)\n"
    ),
}


def _writer_of(path):
    if path.suffix == ".json":
        return json.loads(path.read_text())["writer"]
    state, _ = FlowState.load(path, RBCConfig(nx=48, ny=32))
    return "ab"[int(state.time[0])]


@pytest.mark.parametrize(("kind", "file_name"), [("study file", "study.json"), ("flow state", "state.pt")])
def test_processes_writing_one_file_at_once_leave_it_whole(tmp_path, kind, file_name):
    # each writer waits until the other is ready, then both write for a second at once
    path, ready = tmp_path / file_name, tmp_path / "ready"
    ready.mkdir()
    program = WRITERS[kind] + (
        "import sys, time; from pathlib import Path\n"
        "path, ready, name = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]\n"
        "(ready / name).touch()\n"
        "while len(list(ready.iterdir())) < 2: time.sleep(0.01)\n"
        "end, i = time.time() + 1.0, 0\n"
        "while time.time() < end: write(path, name, i); i += 1\n"
    )
    processes = [
        subprocess.Popen([sys.executable, "-c", program, str(path), str(ready), name], stderr=subprocess.PIPE) for name in "ab"
    ]
    errors = [process.communicate()[1].decode() for process in processes]
    assert [process.returncode for process in processes] == [0, 0], errors
    assert _writer_of(path) in "ab"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ready", file_name]  # no partial file left


def test_a_write_that_fails_halfway_leaves_the_old_file_and_no_partial_file(tmp_path):
    path = tmp_path / "study.json"
    path.write_text("old")

    def write_then_fail(partial):
        partial.write_text("half of the new")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(path, write_then_fail)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["study.json"]
