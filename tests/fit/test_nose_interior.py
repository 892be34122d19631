"""The model's nose interior (Model.interior_vertices): what build-model marks, and that holding it
back until Algorithm 2 keeps a scan's skin bridging the nostrils from pulling the template along.
"""
import numpy as np
import pytest

import scanner


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(str(ict_dir))


def test_the_interior_is_the_nasal_passage_outside_the_fitting_set(tsm, small_model, facekit):
    model = tsm.load_model(str(small_model[0]))
    interior = np.asarray(model.interior_vertices)
    assert len(interior) > 100 and np.all(np.diff(interior) > 0)
    assert not np.isin(interior, np.asarray(facekit.vertex_sets["idx_to_fitting_verts"])).any()
    neutral = np.asarray(facekit.neutral)
    lm = np.asarray(facekit.landmarks68)
    nearest = lambda ids: np.min(np.linalg.norm(neutral[interior][:, None] - neutral[lm[ids]][None], axis=2), 1)
    assert np.all(nearest(range(31, 36)) < nearest(range(36, 68)))


def test_holding_the_interior_back_keeps_the_fit_off_the_bridged_nostrils(tsm, small_model, facekit):
    model = tsm.load_model(str(small_model[0]))
    fitter = tsm.Fitter(model)
    scan = scanner.scanner_scan(facekit, np.random.default_rng(0),
                                scanner.CASES["hair+shoulders, eyes open, frontal, mm"])
    interior = np.asarray(model.interior_vertices)
    errors = {}
    for held_back in (True, False):
        fit = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"],
                         options={"targets": {"interior_in_details_only": held_back}})
        error = np.linalg.norm(np.asarray(fit["fitted"]) - scan["truth"], axis=1) / scan["eye"]
        errors[held_back] = (error[interior].mean(), error.mean())
    assert errors[True][0] < 0.85 * errors[False][0]  # the nostril walls stay inside the nose
    assert errors[True][1] <= errors[False][1]  # and the face slides no more for it
