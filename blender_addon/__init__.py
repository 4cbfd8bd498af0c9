"""kinsynth for Blender: File > Import > Kinematic skeleton (kinsynth).

A thin front end: it runs the kinsynth binary on a pose file, BVH or C3D capture (an argument
list, never a shell, in a temporary folder), imports the glTF it writes, sets the scene's frame
rate and range to the capture's, and keeps the report's fit summary and warnings as custom
properties on the armature. All solving happens in kinsynth.
"""

import json
import os
import shutil
import subprocess
import tempfile

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

bl_info = {
    "name": "Kinematic skeleton (kinsynth)",
    "author": "kinsynth developers",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "File > Import > Kinematic skeleton (kinsynth)",
    "description": "Synthesize a rigged, animated skeleton from captured motion",
    "category": "Import-Export",
}


def _addon_key():
    # The key under which Blender stores this add-on's preferences: the package name, which
    # for an extension is "bl_ext.<repo>.kinsynth" and for a legacy add-on the folder name.
    return __package__ or __name__


class KinsynthPreferences(bpy.types.AddonPreferences):
    bl_idname = _addon_key()

    binary: StringProperty(
        name="kinsynth binary",
        description="Path of the kinsynth executable; empty to find it on PATH",
        subtype="FILE_PATH",
        default="",
    )

    def draw(self, context):
        self.layout.prop(self, "binary")


def find_binary(context):
    """The kinsynth executable: the preference if set, else the one on PATH; None if neither."""
    addon = context.preferences.addons.get(_addon_key())
    configured = addon.preferences.binary if addon else ""
    if configured:
        path = bpy.path.abspath(os.path.expanduser(configured))
        return path if os.path.isfile(path) and os.access(path, os.X_OK) else None
    return shutil.which("kinsynth")


def solve_arguments(binary, capture, out_dir, topology, topology_file, markers, reference_frame):
    """The argument list of `kinsynth solve` for these options."""
    args = [binary, "solve", capture, "--out-dir", out_dir, "--quiet", "--reference-frame", str(reference_frame)]
    if topology == "FILE":
        args += ["--topology", topology_file]
    elif topology != "AUTO":
        args += ["--topology", topology.lower().replace("_", "-")]
    if capture.lower().endswith(".c3d") and markers:
        # Without a marker set a C3D's points are read as point trajectories.
        args += ["--markers", markers]
    return args


class KinsynthError(Exception):
    pass


def run_kinsynth(args):
    """Runs kinsynth; raises KinsynthError with kinsynth's own message when it fails."""
    try:
        done = subprocess.run(args, capture_output=True, text=True, check=False)
    except OSError as e:
        raise KinsynthError(f"cannot run {args[0]}: {e}") from e
    if done.returncode != 0:
        message = done.stderr.strip().splitlines()
        raise KinsynthError(message[-1] if message else f"kinsynth failed with status {done.returncode}")


def set_scene_timing(scene, frame_rate, frame_count):
    """The scene's frame rate and range become the capture's (frame f at f / rate seconds)."""
    fps = max(1, round(frame_rate))
    scene.render.fps = fps
    scene.render.fps_base = fps / frame_rate
    scene.frame_start = 0
    scene.frame_end = max(0, frame_count - 1)


class IMPORT_SCENE_OT_kinsynth(bpy.types.Operator, ImportHelper):
    """Synthesize the kinematic skeleton of a capture with kinsynth and import it"""

    bl_idname = "import_scene.kinsynth"
    bl_label = "Import Kinematic Skeleton"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default="*.json;*.bvh;*.c3d;*.trc;*.csv", options={"HIDDEN"})
    topology: EnumProperty(
        name="Topology",
        items=[
            ("AUTO", "Automatic", "human for a pose file, human-pelvis for a BVH, C3D or point capture"),
            ("HUMAN", "human", "Five chains from the chest"),
            ("HUMAN_PELVIS", "human-pelvis", "Rooted at the pelvis, with a spine joint"),
            ("FILE", "Topology file", "A kinsynth topology file"),
        ],
        default="AUTO",
    )
    topology_file: StringProperty(name="Topology file", subtype="FILE_PATH", default="")
    markers: StringProperty(
        name="Marker set",
        description="C3D only: art-human or a marker-set file; empty reads the points as point trajectories",
        default="",
    )
    reference_frame: IntProperty(name="Reference frame", description="The rest pose", default=0, min=0)

    def execute(self, context):
        binary = find_binary(context)
        if binary is None:
            self.report({"ERROR"}, "kinsynth: the kinsynth binary was not found; set its path in the add-on's preferences")
            return {"CANCELLED"}
        capture = bpy.path.abspath(self.filepath)
        with tempfile.TemporaryDirectory(prefix="kinsynth-") as out_dir:
            args = solve_arguments(
                binary,
                capture,
                out_dir,
                self.topology,
                bpy.path.abspath(self.topology_file),
                self.markers,
                self.reference_frame,
            )
            try:
                run_kinsynth(args)
                with open(os.path.join(out_dir, "skeleton.json"), encoding="utf-8") as f:
                    report = json.load(f)
            except (KinsynthError, OSError, ValueError) as e:
                self.report({"ERROR"}, str(e))
                return {"CANCELLED"}
            scene = context.scene
            before = set(bpy.data.objects)
            set_scene_timing(scene, report["frame_rate"], report["frame_count"])
            result = bpy.ops.import_scene.gltf(filepath=os.path.join(out_dir, "animation.glb"), bone_heuristic="BLENDER")
            if "FINISHED" not in result:
                self.report({"ERROR"}, "kinsynth: the glTF importer failed")
                return {"CANCELLED"}
        armatures = [o for o in bpy.data.objects if o not in before and o.type == "ARMATURE"]
        for arm in armatures:
            fit = report.get("fit", {})
            arm["kinsynth_source"] = capture
            arm["kinsynth_frame_rate"] = report["frame_rate"]
            arm["kinsynth_frame_count"] = report["frame_count"]
            arm["kinsynth_position_rms_m"] = fit.get("position_rms_m", 0.0)
            arm["kinsynth_orientation_rms_deg"] = fit.get("orientation_rms_deg", 0.0)
            arm["kinsynth_warnings"] = "\n".join(report.get("warnings", []))
        for w in report.get("warnings", []):
            self.report({"WARNING"}, f"kinsynth: {w}")
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(IMPORT_SCENE_OT_kinsynth.bl_idname, text="Kinematic skeleton (kinsynth)")


classes = (KinsynthPreferences, IMPORT_SCENE_OT_kinsynth)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
