"""The panel's workflow (run inside Blender): Add Face on the selected scan, Landmarks, Fit, Edit,
Export; buttons greyed out by poll with the reason; the selection and the tool settings kept
across the steps; labels that fit the sidebar; what the fit reports."""
import types

import bpy
import numpy as np

from bl_helpers import *  # noqa: F401,F403

PANELS = ("TSPLINEMM_PT_main", "TSPLINEMM_PT_landmarks", "TSPLINEMM_PT_fit", "TSPLINEMM_PT_identity",
          "TSPLINEMM_PT_expression", "TSPLINEMM_PT_export")


def eye_distance(points):
    return float(np.linalg.norm(points[1507] - points[3721]))  # the ICT template's outer eye corners


def test_add_face_on_the_selected_scan_sits_over_it_at_its_size(scan_data):
    scan = scan_object(scan_data)
    select_only(scan)
    assert bpy.ops.tsplinemm.add_face() == {"FINISHED"}
    face = bpy.context.active_object
    assert face.tsplinemm.role == "FACE" and face.tsplinemm.scan == scan
    assert scan.select_get() and face.select_get()  # the scan stays selected for the next step
    shown = evaluated_coords(face) @ np.array(face.matrix_world.to_3x3()).T + np.array(face.matrix_world.translation)
    truth = scan_data["truth"]
    assert abs(eye_distance(shown) / scan_data["eye"] - 1.0) < 0.25
    assert np.linalg.norm(shown.mean(axis=0) - truth.mean(axis=0)) < 0.5 * scan_data["eye"]
    # Without a scan: at the 3D cursor at real size, as before.
    select_only(face)
    face.select_set(False)
    bpy.context.view_layer.objects.active = None
    assert bpy.ops.tsplinemm.add_face() == {"FINISHED"}
    assert abs(bpy.context.active_object.matrix_world.to_scale()[0] - 0.01) < 1e-9


def test_fit_and_landmark_buttons_are_greyed_out_without_a_scan(scan_data):
    face, cage = add_face()
    select_only(face)
    for op in (bpy.ops.tsplinemm.fit_scan, bpy.ops.tsplinemm.place_landmarks):
        assert not op.poll()
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.fit_scan.poll() and bpy.ops.tsplinemm.place_landmarks.poll()
    face.tsplinemm.scan = scan  # remembered (Add Face on it, Place Landmarks, a fit)
    select_only(face)
    assert bpy.ops.tsplinemm.fit_scan.poll()
    bpy.data.objects.remove(scan)
    assert not bpy.ops.tsplinemm.fit_scan.poll()


def test_landmarks_then_fit_without_reselecting(model, scan_data):
    scan = scan_object(scan_data)
    select_only(scan)
    assert bpy.ops.tsplinemm.add_face() == {"FINISHED"}
    face = bpy.context.active_object
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="REQUIRED") == {"FINISHED"}
    first = sub("landmarks").landmark_objects(face)[0]
    select_only(first)  # what the UI leaves selected: the landmark to move
    assert bpy.ops.tsplinemm.fit_scan.poll()
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"FINISHED"}
    assert bpy.context.active_object == face and face.select_get() and scan.select_get()
    pg = face.tsplinemm
    assert pg.fit_converged
    assert "% of the eye distance" in pg.fit_summary and "mean distance" in pg.fit_summary
    # The sliders show what the fit found (each mode's mean over the units), the units the rest.
    values = np.array([item.value for item in pg.expression])
    assert np.abs(values).max() > 1e-3
    alpha, beta = sub("face_data").coefficients(face)
    units = np.array([list(item.units) for item in pg.expression])
    np.testing.assert_allclose(beta, units + values[:, None], atol=1e-6)
    np.testing.assert_allclose(units.mean(axis=1), 0.0, atol=1e-5)


def test_distances_are_shown_in_the_scans_units():
    length_text = sub("fitting").length_text
    assert length_text(0.119, 95.0) == "0.119 mm"  # a scan in millimetres (the eye distance in them)
    assert length_text(0.0119, 9.2) == "0.0119 cm"
    assert length_text(1.2e-4, 0.1) == "0.00012 m"
    assert length_text(0.005, 3.7) == "0.005 in"


def test_a_fit_that_did_not_converge_is_flagged(scan_data, monkeypatch):
    fitting = sub("fitting")
    real = fitting.run_fit

    def not_converged(*args, **kwargs):
        return dict(real(*args, **kwargs), converged=False)

    monkeypatch.setattr(fitting, "run_fit", not_converged)
    face, cage = add_face()
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"FINISHED"}
    assert not face.tsplinemm.fit_converged and "not converged" in face.tsplinemm.fit_summary
    text = " ".join(t for kind, t in draw(bpy.types.TSPLINEMM_PT_fit) if kind == "label")
    assert "may be wrong" in text and "placing landmarks" in text


def test_a_fit_the_report_calls_doubtful_is_flagged_with_its_reasons(scan_data, monkeypatch):
    fitting = sub("fitting")
    real = fitting.run_fit

    def doubtful(*args, **kwargs):
        result = real(*args, **kwargs)
        result["report"]["reliability"].update(doubtful=True, reasons=["only 3 % of the mouth met the scan"])
        return result

    monkeypatch.setattr(fitting, "run_fit", doubtful)
    face, cage = add_face()
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"FINISHED"}
    pg = face.tsplinemm
    assert not pg.fit_converged and pg.fit_summary.endswith("(only 3 % of the mouth met the scan)")
    text = " ".join(t for kind, t in draw(bpy.types.TSPLINEMM_PT_fit) if kind == "label")
    assert "may be wrong" in text and "placing landmarks" in text


def test_fit_buttons_say_what_each_method_does():
    op = bpy.types.TSPLINEMM_OT_fit_scan
    ref = op.description(bpy.context, types.SimpleNamespace(method="tsmm-ref"))
    su = op.description(bpy.context, types.SimpleNamespace(method="tsmm-su"))
    assert ref != su and "pick it" in ref and "pick it" in su


def test_snapping_placed_for_landmarks_is_restored(scan_data):
    ts = bpy.context.scene.tool_settings
    ts.use_snap, ts.snap_elements = False, {"VERTEX"}
    landmarks = sub("landmarks")
    landmarks.snap_to_scan(bpy.context.scene)
    assert ts.use_snap and ts.snap_elements == {"FACE"}
    landmarks.snap_to_scan(bpy.context.scene)  # twice: the first saved settings are kept
    face, cage = add_face()  # something else becomes active: the landmark step is over
    bpy.context.view_layer.update()
    assert not ts.use_snap and ts.snap_elements == {"VERTEX"}
    assert not landmarks.restore_snap(bpy.context.scene)


def test_every_label_fits_the_default_sidebar(scan_data):
    width = sub("panels").WIDTH
    texts = [t for kind, t in draw(bpy.types.TSPLINEMM_PT_main) if kind in ("label", "text")]
    scan = scan_object(scan_data)
    select_only(scan)
    assert bpy.ops.tsplinemm.add_face() == {"FINISHED"}
    face = bpy.context.active_object
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="REQUIRED") == {"FINISHED"}
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"FINISHED"}
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    bpy.context.scene.tsplinemm.show_unit_sliders = True
    for name in PANELS:
        texts += [t for kind, t in draw(getattr(bpy.types, name)) if kind in ("label", "text")]
    too_long = [t for t in texts if len(t) > width + 4]  # "Face: TSplineFace" and names may add a few
    assert not too_long, too_long
