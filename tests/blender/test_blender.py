"""kinsynth's files in a real Blender (the bpy wheel, headless): where every joint lands in
every frame, against the report, after Blender's own glTF and BVH importers; and the add-on."""

import json
import math
import os
import subprocess
import sys
import zipfile

import addon_utils
import bpy
import pytest
from mathutils import Vector

from conftest import REPO, fcurves, kinsynth_bin, load_report, run, to_blender

TOLERANCE_M = 1e-4


def armature():
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(arms) == 1, [o.name for o in bpy.data.objects]
    return arms[0]


def worst_head_error(arm, report, frames, first_frame=0):
    """Largest distance, over the frames and joints, between a bone's head and the report;
    capture frame f is scene frame `first_frame + f`."""
    worst = 0.0
    scene = bpy.context.scene
    for f in frames:
        scene.frame_set(first_frame + f)
        for joint in report["joints"]:
            p = joint["positions"][f]
            if p is None:
                continue
            head = arm.matrix_world @ arm.pose.bones[joint["name"]].head
            worst = max(worst, (head - Vector(to_blender(p))).length)
    return worst


def test_gltf_bones_follow_the_report(capture):
    report = load_report(capture / "report.json")
    truth = load_report(capture / "truth.json")
    scene = bpy.context.scene
    scene.render.fps = round(report["frame_rate"])
    assert "FINISHED" in bpy.ops.import_scene.gltf(filepath=str(capture / "a.glb"), bone_heuristic="BLENDER")
    arm = armature()
    frames = range(report["frame_count"])
    err = worst_head_error(arm, report, frames)
    assert err <= TOLERANCE_M, f"bone heads off the report by up to {err * 1e3:.4f} mm"
    # Against the truth the distance is the solver's error, not the export's: bounded loosely.
    assert worst_head_error(arm, truth, frames) < 0.02
    # Revolute joints: the bone's X axis is the joint axis.
    for joint in report["joints"]:
        if joint["type"] != "revolute":
            continue
        bone = arm.data.bones[joint["name"]]
        x = (arm.matrix_world.to_3x3() @ bone.matrix_local.to_3x3()).col[0].normalized()
        axis = Vector(to_blender(joint["axis_reference"])).normalized()
        angle = math.degrees(x.angle(axis))
        assert angle <= 0.01, f"{joint['name']}: bone X {angle:.4f} degrees off the axis"
    # One key per frame at the capture's rate.
    action = arm.animation_data.action
    curves = fcurves(action)
    assert curves
    for fc in curves:
        keys = [k.co[0] for k in fc.keyframe_points]
        assert len(keys) == report["frame_count"], fc.data_path
        assert all(abs(k - i) < 1e-3 for i, k in enumerate(keys)), fc.data_path


@pytest.mark.parametrize("name,scale", [("m.bvh", 1.0), ("cm.bvh", 0.01)])
def test_bvh_bones_follow_the_report(capture, name, scale):
    report = load_report(capture / "report.json")
    bpy.ops.import_anim.bvh(filepath=str(capture / name), global_scale=scale, frame_start=1, use_fps_scale=False)
    arm = armature()
    # Blender's BVH importer puts the first motion line at frame_start.
    err = worst_head_error(arm, report, range(report["frame_count"]), first_frame=1)
    assert err <= TOLERANCE_M, f"{name}: bone heads off the report by up to {err * 1e3:.4f} mm"


@pytest.fixture
def addon(tmp_path):
    """The add-on enabled from the source folder as a legacy add-on named kinsynth."""
    (tmp_path / "kinsynth").symlink_to(REPO / "blender_addon", target_is_directory=True)
    sys.path.insert(0, str(tmp_path))
    try:
        mod = addon_utils.enable("kinsynth", default_set=True)
        assert mod is not None, "the add-on did not enable"
        bpy.context.preferences.addons["kinsynth"].preferences.binary = kinsynth_bin()
        yield mod
    finally:
        addon_utils.disable("kinsynth")
        sys.path.remove(str(tmp_path))
        sys.modules.pop("kinsynth", None)


def test_addon_imports_a_capture(addon, capture):
    scene = bpy.context.scene
    assert "FINISHED" in bpy.ops.import_scene.kinsynth(filepath=str(capture / "poses.json"))
    report = load_report(capture / "report.json")
    arm = armature()
    assert scene.frame_start == 0 and scene.frame_end == report["frame_count"] - 1
    assert abs(scene.render.fps / scene.render.fps_base - report["frame_rate"]) < 1e-9
    assert arm.animation_data.action is not None
    assert fcurves(arm.animation_data.action)
    assert arm["kinsynth_frame_count"] == report["frame_count"]
    assert abs(arm["kinsynth_position_rms_m"] - report["fit"]["position_rms_m"]) < 1e-12
    assert "outliers" in arm["kinsynth_warnings"] or "not measured" in arm["kinsynth_warnings"]
    assert worst_head_error(arm, report, range(0, report["frame_count"], 7)) <= TOLERANCE_M


def test_addon_reports_kinsynth_errors_and_leaves_the_scene(addon, tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text("this is not json")
    bpy.ops.mesh.primitive_cube_add()
    before = sorted(o.name for o in bpy.data.objects)
    fps = bpy.context.scene.render.fps
    with pytest.raises(RuntimeError) as e:
        bpy.ops.import_scene.kinsynth(filepath=str(broken))
    assert "broken.json" in str(e.value) and "not valid JSON" in str(e.value), str(e.value)
    assert sorted(o.name for o in bpy.data.objects) == before
    assert bpy.context.scene.render.fps == fps


def test_addon_without_a_binary_cancels(addon, capture):
    bpy.context.preferences.addons["kinsynth"].preferences.binary = "/no/such/kinsynth"
    with pytest.raises(RuntimeError) as e:
        bpy.ops.import_scene.kinsynth(filepath=str(capture / "poses.json"))
    assert "binary was not found" in str(e.value)
    assert not [o for o in bpy.data.objects if o.type == "ARMATURE"]


def test_manifest_declares_an_extension():
    import tomllib

    with open(REPO / "blender_addon" / "blender_manifest.toml", "rb") as f:
        manifest = tomllib.load(f)
    assert manifest["type"] == "add-on" and manifest["id"] == "kinsynth"
    assert tuple(int(x) for x in manifest["blender_version_min"].split(".")) >= (4, 2, 0)
    assert "files" in manifest["permissions"]


def test_addon_installs_and_runs_as_an_extension(capture, tmp_path):
    """Packaged by scripts/package-addon (the README's way) and installed through Blender's
    extension system (in a separate Blender with its own user folder), the add-on registers
    and imports a capture."""
    package = tmp_path / "kinsynth.zip"
    made = subprocess.run([str(REPO / "scripts" / "package-addon"), str(package)], capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    with zipfile.ZipFile(package) as z:
        assert sorted(z.namelist()) == ["__init__.py", "blender_manifest.toml"], z.namelist()
    script = f"""
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath={str(package)!r}, repo="user_default", enable_on_install=True)
key = "bl_ext.user_default.kinsynth"
bpy.context.preferences.addons[key].preferences.binary = {kinsynth_bin()!r}
bpy.ops.import_scene.kinsynth(filepath={str(capture / "poses.json")!r})
arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
print("ARMATURES", len(arms), arms[0]["kinsynth_frame_count"] if arms else None)
"""
    env = dict(os.environ, HOME=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    frames = load_report(capture / "report.json")["frame_count"]
    assert f"ARMATURES 1 {frames}" in done.stdout, done.stdout[-2000:] + done.stderr[-2000:]


# Free joints: a prop of two segments on the root, a lone ball on a moving segment.
FREE_TOPOLOGY = {"root": "base", "joints": [
    {"name": "j1", "type": "spherical", "parent": "base", "child": "a"},
    {"name": "j2", "type": "revolute", "parent": "a", "child": "b"},
    {"name": "prop", "type": "free", "parent": "base", "child": "stick"},
    {"name": "tip", "type": "spherical", "parent": "stick", "child": "tip_part"},
    {"name": "ball", "type": "free", "parent": "a", "child": "ball_body"}]}


@pytest.fixture(scope="session")
def free_capture(tmp_path_factory):
    d = tmp_path_factory.mktemp("free")
    (d / "free.json").write_text(json.dumps(FREE_TOPOLOGY), encoding="utf-8")
    run("generate", "--topology", "free.json", "--out", "poses.json", "--frames", "120", "--seed", "2",
        "--noise-mm", "0.5", cwd=d)
    run("solve", "poses.json", "--topology", "free.json", "--report", "report.json", "--glb", "f.glb",
        "--bvh", "f.bvh", "--quiet", cwd=d)
    return d


@pytest.mark.parametrize("name", ["f.glb", "f.bvh"])
def test_free_joints_slide_in_blender(free_capture, name):
    report = load_report(free_capture / "report.json")
    path = str(free_capture / name)
    bpy.context.scene.render.fps = round(report["frame_rate"])
    if name.endswith(".glb"):
        assert "FINISHED" in bpy.ops.import_scene.gltf(filepath=path, bone_heuristic="BLENDER")
        first = 0
    else:
        assert "FINISHED" in bpy.ops.import_anim.bvh(filepath=path, frame_start=1, use_fps_scale=False)
        first = 1
    arm = armature()
    frames = range(report["frame_count"])
    err = worst_head_error(arm, report, frames, first_frame=first)
    assert err <= TOLERANCE_M, f"{name}: bone heads off the report by up to {err * 1e3:.4f} mm"
    # The free joints' bones slide against their parents' (a turning joint keeps its distance).
    for joint, parent in (("prop", "base"), ("ball", "j1")):
        gaps = []
        for f in frames:
            bpy.context.scene.frame_set(first + f)
            gaps.append((arm.pose.bones[joint].head - arm.pose.bones[parent].head).length)
        assert max(gaps) - min(gaps) > 0.05, f"{name}: {joint} slides {max(gaps) - min(gaps):.3f} m at most"
