"""Shared helpers of the headless Blender checks: they run inside the bpy 5.0.1 wheel's
Python, with the kinsynth binary named by KINSYNTH_BIN (scripts/test sets both up)."""

import json
import os
import subprocess
from pathlib import Path

import bpy
import pytest

REPO = Path(__file__).resolve().parents[2]


def kinsynth_bin():
    path = os.environ.get("KINSYNTH_BIN")
    if not path or not os.path.isfile(path):
        pytest.fail("KINSYNTH_BIN must name the kinsynth binary: run scripts/test")
    return path


def run(*args, cwd):
    """Runs kinsynth; fails the test with its stderr when it fails."""
    done = subprocess.run([kinsynth_bin(), *map(str, args)], cwd=cwd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done


def load_report(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def to_blender(p):
    """glTF and BVH are Y-up, Blender Z-up: (x, y, z) -> (x, -z, y)."""
    return (p[0], -p[2], p[1])


def fcurves(action):
    """Every F-curve of an action (layered actions in Blender 4.4+, plain ones before)."""
    curves = []
    for layer in getattr(action, "layers", []):
        for strip in layer.strips:
            for bag in strip.channelbags:
                curves.extend(bag.fcurves)
    if not curves and hasattr(action, "fcurves"):
        curves.extend(action.fcurves)
    return curves


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


@pytest.fixture(scope="session")
def capture(tmp_path_factory):
    """A generated capture (noise, a glitch or two, a gap) solved to every output."""
    d = tmp_path_factory.mktemp("capture")
    run("generate", "--out", "poses.json", "--truth", "truth.json", "--frames", "120", "--seed", "4",
        "--noise-mm", "1", "--noise-deg", "0.5", "--outliers", "0.01", "--gaps", "1", cwd=d)
    run("solve", "poses.json", "--report", "report.json", "--glb", "a.glb", "--bvh", "m.bvh", "--quiet", cwd=d)
    run("solve", "poses.json", "--bvh", "cm.bvh", "--bvh-units", "cm", "--quiet", cwd=d)
    return d
