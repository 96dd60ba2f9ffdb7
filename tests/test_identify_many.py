"""Several recordings of one rig fitted together: one transfer path shared, one defect each
(`bearing_jax.identify.identify_many`, `bearing-jax identify A B ... --same-rig`)."""

import functools
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.cli import main
from bearing_jax.identify import (
    BootstrapStd,
    Bounds,
    IdentifyOptions,
    LossWeights,
    TransferPathFit,
    identify_many,
)
from bearing_jax.identify import many as many_module
from bearing_jax.identify.fit import needs_refining
from bearing_jax.identify.many import joint_evaluators, others_medians, recording_weights
from bearing_jax.identify.parameters import to_unconstrained
from bearing_jax.identify.transfer_path import TransferPath, apply_path

FS = 12_000.0
# Recordings the fit's model reproduces: the defect's housing signal through a one-mode path,
# 20 dB of sensor noise. The rig's two (one width, two d_r and speeds) and one of another rig.
RIG_PATH, OTHER_PATH = (4200.0, 0.04), (2200.0, 0.04)
CASES = [
    (0.5e-3, 3e-6, 1750.0, RIG_PATH),
    (0.5e-3, 6e-6, 1790.0, RIG_PATH),
    (0.6e-3, 4e-6, 1750.0, OTHER_PATH),
]
# Two more of the rig, for a set whose median fit alone is one of the rig's.
MORE = [(0.45e-3, 5e-6, 1750.0, RIG_PATH), (0.55e-3, 3.5e-6, 1790.0, RIG_PATH)]
# Tiny windows and budgets, one start (at the rig's width, the path near the rig's): the test
# checks the joint fit's plumbing and std, not the search.
SETTINGS = dict(
    n_starts=1, max_iterations=6, interval_scan=0, sim_duration=0.1, start=(0.5e-3, 4e-6)
)
PATH_START = TransferPath(jnp.asarray([4000.0]), jnp.asarray([0.05]), jnp.asarray([1.0]))


def _recording(width: float, depth: float, rpm: float, mode, seed: int) -> np.ndarray:
    """0.25 s of an outer-race defect through the one-mode path `mode` (Hz, damping ratio)."""
    path = TransferPath(jnp.asarray([mode[0]]), jnp.asarray([mode[1]]), jnp.asarray([1.0]))
    defect = bj.OuterRaceDefect(width=width, depth=depth)
    x = apply_path(bj.simulate(defect, rpm=rpm, duration=0.25, fs=FS).signal, FS, path)
    return np.asarray(bj.add_sensor_noise(x, snr_db=20.0, seed=seed))


@pytest.fixture(scope="module")
def rig_recordings():
    return [_recording(*case, seed=k) for k, case in enumerate(CASES)]


@pytest.fixture(scope="module")
def joint(rig_recordings):
    reports = []
    # The bootstrap std: the noise's scatter and bias at the fit (the Laplace std alone
    # under-covers at 20 dB, identify/README.md).
    path = TransferPathFit(1, start=PATH_START)
    options = IdentifyOptions(transfer_path=path, std=BootstrapStd(draws=8), **SETTINGS)
    rpms = [case[2] for case in CASES]
    fit = identify_many(
        rig_recordings, FS, rpms, fault="outer", options=options,
        progress=lambda *report: reports.append(report),
    )  # fmt: skip
    return fit, reports


def test_one_path_shared_and_a_recording_of_another_rig_stands_out(joint):
    joint, _ = joint
    assert len(joint.results) == 3
    assert all(r.refined_starts == 0 for r in joint.results)  # one start each
    # One path: the rig the most recordings share.
    assert float(joint.path.frequencies_hz[0]) == pytest.approx(RIG_PATH[0], rel=0.05)
    for result in joint.results:
        assert result.path is joint.path
    same, other = [r.loss for r in joint.results[:2]], joint.results[2].loss
    # The recording of another rig is the one the shared path follows worst (its own loss),
    # and its warnings say so.
    assert other > max(same)
    assert any("does not reproduce" in w for w in joint.results[2].warnings())
    # ... and that it stands out of the set: far above the median of the others' losses.
    median = joint.results[2].set_median_loss
    assert median == pytest.approx(np.median([r.loss for r in joint.results[:2]]), rel=1e-9)
    outliers = [any("than the median" in w for w in r.warnings()) for r in joint.results]
    assert outliers == [False, False, True]
    assert joint.loss == pytest.approx(sum(r.loss for r in joint.results), rel=1e-6)


def test_widths_the_joint_data_determine_get_a_finite_std_that_covers_the_truth(joint):
    joint, _ = joint
    # The std is the marginal over the shared path and the other recordings' defects.
    for result, (width, *_) in zip(joint.results[:2], CASES[:2], strict=True):
        assert 0 < result.std_parts["laplace"][0] <= result.width_std < np.inf
        assert abs(result.width - width) < 3 * result.width_std, (result.width, result.std_parts)


def test_progress_reports_each_fit_alone_then_the_joint_fit(joint):
    joint, reports = joint
    stages = [recording for recording, _, _ in reports]
    assert stages == sorted(stages, key=lambda s: len(CASES) if s is None else s)
    assert {s for s, i, _ in reports if i == 0} == {0, 1, 2, None}
    # The joint fit's loss: the recordings' own losses, weighted (`recording_weights`).
    losses = np.asarray([r.loss for r in joint.results])
    weighted = float(np.sum(recording_weights(losses) * losses))
    assert reports[-1][2] == pytest.approx(weighted, rel=1e-9)


def test_a_fit_alone_far_above_the_sets_is_refined_and_another_rig_still_shows(
    rig_recordings, monkeypatch
):
    # Four recordings of the rig and the one of another rig. The first recording's starts
    # ranked worst first: its fit alone starts at 2.5 mm and ends in another valley, far above
    # the median of the set's fits alone, so it is refined from the next-ranked start outside
    # that valley. The rig's others end near their noise and run from their best start alone.
    xs = [*rig_recordings[:2], *(_recording(*case, seed=3 + k) for k, case in enumerate(MORE))]
    xs.append(rig_recordings[2])
    cases = [*CASES[:2], *MORE, CASES[2]]
    ranked, calls = many_module._start_losses, []

    def first_reversed(ev, rows):
        calls.append(len(rows))
        return -ranked(ev, rows) if len(calls) == 1 else ranked(ev, rows)

    monkeypatch.setattr(many_module, "_start_losses", first_reversed)
    reports = []
    path = TransferPathFit(1, start=PATH_START)
    options = IdentifyOptions(transfer_path=path, **{**SETTINGS, "n_starts": 3})
    joint = identify_many(
        xs, FS, [case[2] for case in cases], fault="outer", options=options,
        progress=lambda *report: reports.append(report),
    )  # fmt: skip
    refined = [r.refined_starts for r in joint.results]
    assert 1 <= refined[0] <= options.refine_starts and refined[1:4] == [0, 0, 0]
    firsts = [0, 1, 2, 3, 4] + [0] * refined[0] + [4] * refined[4] + [None]
    assert [s for s, i, _ in reports if i == 0] == firsts
    assert joint.results[0].width == pytest.approx(cases[0][0], rel=0.05)
    # The recording of another rig, refined or not, still stands out by its own loss.
    assert joint.results[4].loss > max(r.loss for r in joint.results[:4])
    assert any("does not reproduce" in w for w in joint.results[4].warnings())
    outliers = [any("than the median" in w for w in r.warnings()) for r in joint.results]
    assert outliers == [False] * 4 + [True]


def test_cli_same_rig_fits_files_together(tmp_path, capsys, rig_recordings):
    paths = []
    for k in (0, 2):  # one speed: the two fits alone share their compiled programs
        paths.append(tmp_path / f"r{k}.npz")
        np.savez(paths[-1], signal=rig_recordings[k], fs=FS, rpm=CASES[k][2])
    files = [str(p) for p in paths]
    argv = ["identify", *files, "--fault", "outer", "--force", "--starts", "2"]
    # Several files without --same-rig: refused with a message.
    assert main(argv) == 2
    assert "--same-rig" in capsys.readouterr().err
    code = main([*argv, "--same-rig", "--max-iterations", "2", "--json"])
    captured = capsys.readouterr()
    out = json.loads(captured.out)  # stdout: one JSON value, the progress on stderr
    assert code in (0, 1)
    assert "recording 1/2 alone, iteration" in captured.err
    assert "joint fit, iteration" in captured.err
    assert [r["file"] for r in out["recordings"]] == files
    assert all("transfer_path" in r for r in out["recordings"])


def test_recording_weights_keep_a_misfit_recording_from_outweighing_the_rest():
    # Fitted as well as the others' median or better: 1; worse: that median over its loss.
    weights = recording_weights([2.0, 3.0, 3.0, 400.0, np.inf])
    np.testing.assert_allclose(weights, [1.0, 1.0, 1.0, 3.0 / 400.0, 1.0])
    # The weighted misfit of the odd one is the others' median loss (3), not a hundred times it.
    assert weights[3] * 400.0 == pytest.approx(3.0)
    # In a set of two, the odd one is weighed against the other alone (the median of both,
    # their mean, would leave it half its weight); nothing to compare with keeps weight 1.
    np.testing.assert_allclose(recording_weights([3.0, 400.0]), [1.0, 3.0 / 400.0])
    np.testing.assert_allclose(recording_weights([400.0, np.inf]), [1.0, 1.0])


def test_a_recording_in_another_valley_stands_out_of_a_set_of_two():
    # With its own loss in the median, one recording of two never exceeds the median by the
    # outlier ratio (the median of two is their mean); against the others' median it does.
    for losses in ([40.0, 400.0], [40.0, 45.0, 400.0]):
        medians = others_medians(losses)
        flagged = [needs_refining(loss, m) for loss, m in zip(losses, medians, strict=True)]
        assert flagged == [False] * (len(losses) - 1) + [True]
    assert not needs_refining(400.0, float(np.median([40.0, 400.0])))  # the whole set's
    # A set fitted to a common misfit refines none.
    common = [40.0, 60.0]
    assert not any(map(needs_refining, common, others_medians(common)))
    assert others_medians([5.0]) == [None] and others_medians([5.0, np.nan]) == [None, 5.0]


# Two inner-race recordings of one rig whose own windows differ: the whole shaft turns closest
# to 0.5 s are 14 at the first speed (5840 samples) and 15 at the second (6016).
TWO_SPEEDS = (1726.1, 1795.1)
INNER_DEFECT = (0.5e-3, 4e-6)


@functools.cache
def _two_speed_evaluators():
    """The evaluators `identify_many` fits noise-free 0.6 s recordings at `TWO_SPEEDS` with,
    no transfer path (the simulated channel as it is)."""
    defect = bj.InnerRaceDefect(*INNER_DEFECT)
    xs = [np.asarray(bj.simulate(defect, rpm=r, duration=0.6, fs=FS).signal) for r in TWO_SPEEDS]
    bounds = Bounds.for_bearing("6205", "inner")
    options = IdentifyOptions()
    model = ("inner", "6205", None, bounds, LossWeights(), options)
    return joint_evaluators(xs, FS, TWO_SPEEDS, *model), bounds


def _compile_key(problem):
    """What `eqx.filter_jit` compiles a program of `problem` for: its tree's structure (the
    static fields among it), its other non-array leaves, its arrays' shapes and dtypes."""
    leaves, structure = jax.tree.flatten(problem)
    kinds = [
        (np.shape(x), jnp.result_type(x), getattr(x, "weak_type", False)) if eqx.is_array(x) else x
        for x in leaves
    ]
    return structure, kinds


def test_recordings_at_two_speeds_share_one_window_and_one_compiled_shape():
    options = IdentifyOptions()
    own = [round(options.window_seconds("inner", r) * FS) for r in TWO_SPEEDS]
    assert own == [5840, 6016]
    # A single recording's window is its own (`identify`'s).
    assert options.shared_window_samples("inner", TWO_SPEEDS[:1], FS) == own[0]
    shared = options.shared_window_samples("inner", TWO_SPEEDS, FS)
    assert own[0] <= shared <= own[1]
    turns = shared * np.asarray(TWO_SPEEDS) / (60.0 * FS)
    assert np.max(np.abs(turns - np.round(turns))) < 0.25  # 14.22 and 14.78 turns
    evaluators, _ = _two_speed_evaluators()
    a, b = (e.problem for e in evaluators)
    assert a.n_samples == b.n_samples == shared
    assert _compile_key(a) == _compile_key(b)  # one compiled simulation and evaluation
    assert float(a.rpm) != float(b.rpm)  # the speed is traced, each recording's own


def test_the_shared_window_reads_each_speed_as_the_model_does():
    # At the truth of each noise-free recording the model's single window and the recording's
    # windows, both of the shared length, agree as in the recording's own whole-turn window
    # (measured: loss 5.2e-4 and 1.17e-3, against 6.7e-4 and 1.13e-3 in their own 14 and 15
    # turns); a window that blends lines reads 4 and more (the 6203 in 15 turns).
    evaluators, bounds = _two_speed_evaluators()
    for e, rpm in zip(evaluators, TWO_SPEEDS, strict=True):
        u = to_unconstrained(*INNER_DEFECT, bounds, rpm, rpm)
        assert e.at_prediction(np.asarray(u))[2] < 5e-3
