"""magtensor_client against a running server. Each reference is independent of the code under
test: the truth given to simulate, another wire carrying the same request, many noise draws."""

from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

from magtensor_client import Client, MagtensorError, StreamBatchError

HERE = pathlib.Path(__file__).resolve().parent
SOURCE = {"position_m": [0.0, 0.0, 0.0], "moment_am2": [4.5e7, 1e5, 1e6]}
NOMINAL = {"half_baseline_m": 0.5}
LINE = {"start_m": [-300, 20, 100], "end_m": [300, 20, 100], "points": 61}


def test_simulate_then_nonlinear_localize_finds_the_source(client):
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE, line=LINE)
    assert sim.readings_nt.shape == (61, 4, 3)
    assert sim.position_m.shape == (61, 3)
    np.testing.assert_allclose(sim.position_m[:, 0], np.linspace(-300, 300, 61), atol=1e-9)
    est = client.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg, gradiometer=NOMINAL, background="none", method="nonlinear")
    assert len(est) == 61 and np.all(est.status == "ok")
    # The exact forward model inverted: the source to within a micrometre, the moment to 1e-6.
    assert np.max(np.abs(est.source_position_m - SOURCE["position_m"])) < 1e-6
    np.testing.assert_allclose(est.moment_am2, np.tile(SOURCE["moment_am2"], (61, 1)), rtol=1e-6)
    assert est.iterations is not None and np.all(est.iterations >= 1)
    assert est.converged is not None and np.all(est.converged)
    # With σ drawn and not told, the job pools each fit's own σ (ν = 6 a sample) on both wires.
    noisy = client.simulate(gradiometer=NOMINAL, source=SOURCE, line=LINE, noise={"sigma_nt": 0.05, "seed": 4})
    for wire in ("protobuf", "json"):
        est = client.localize(noisy.position_m, noisy.readings_nt, heading_deg=noisy.heading_deg, gradiometer=NOMINAL,
                              background="none", method="nonlinear", wire=wire)
        pooled = est.noise_estimate
        assert pooled["dof"] == 6 * 61 and pooled["estimates"] == 61
        assert 0.85 < pooled["sigma_nt"] / 0.05 < 1.15, pooled


def test_the_wires_give_the_same_numbers_as_simulate_s_own_euler(client):
    g = {"half_baseline_m": 0.5, "sensor_offsets_m": [[0.005, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]}
    sim = client.simulate(gradiometer=g, source=SOURCE, line=LINE, noise={"sigma_nt": 0.001, "seed": 3})
    # simulate localises with the nominal instrument: the same request to localize, two wires.
    kw = dict(heading_deg=sim.heading_deg, gradiometer=NOMINAL, background="none", sigma_nt=0.001)
    pb = client.localize(sim.position_m, sim.readings_nt, **kw)
    js = client.localize(sim.position_m, sim.readings_nt, wire="json", **kw)
    stream = list(client.localize_stream([(sim.position_m[:30], sim.readings_nt[:30], sim.heading_deg[:30]),
                                          (sim.position_m[30:], sim.readings_nt[30:], sim.heading_deg[30:])],
                                         gradiometer=NOMINAL, background="none", sigma_nt=0.001))
    assert [len(s) for s in stream] == [30, 31]
    ref = sim.estimates
    assert ref is not None
    for name in ("source_position_m", "moment_am2", "range_m", "position_std_m", "position_covariance_m2"):
        got = getattr(pb, name)
        # The three wires carry one job: bit for bit.
        np.testing.assert_array_equal(getattr(js, name), got, err_msg=name)
        np.testing.assert_array_equal(np.concatenate([getattr(s, name) for s in stream]), got, err_msg=name)
        # simulate's Euler runs sample by sample, localize's in lanes: equal to rounding.
        want = getattr(ref, name)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max(), err_msg=name)
    assert list(pb.status) == list(ref.status) == list(js.status)
    # Without noise, the ignored 5 mm offset costs metres at the line's ends, as predicted.
    clean = client.simulate(gradiometer=g, source=SOURCE, line=LINE)
    assert clean.location_error_m is not None and clean.location_error_m.max() > 1.0
    assert clean.predicted_location_error_m is not None
    np.testing.assert_allclose(clean.predicted_location_error_m, clean.location_error_m, rtol=0.1, atol=0.05)


def test_euler_standard_errors_are_honest_over_many_draws(client):
    # 400 stations at one place: 400 independent noise draws of the same sample.
    station = {"position_m": [60.0, 20.0, 100.0], "heading_deg": 30.0}
    sigma = 0.01
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE, stations=[station] * 400,
                          noise={"sigma_nt": sigma, "seed": 11}, skip_estimates=True)
    est = client.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg, gradiometer=NOMINAL, background="none", sigma_nt=sigma)
    assert est.position_std_m is not None
    # The error's scatter about its mean (Euler has a bias from the finite baseline) against
    # the reported standard error.
    err = est.source_position_m - est.source_position_m.mean(axis=0)
    z = err / est.position_std_m
    rms = np.sqrt(np.mean(z**2, axis=0))
    assert np.all((rms > 0.85) & (rms < 1.15)), rms


def test_calibrate_recovers_delta_h(client):
    true = {"half_baseline_m": 0.5, "sensor_offsets_m": [[0.005, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]}
    headings = np.arange(12) * 30.0
    stations = [{"position_m": [20.0, 20.0, 100.0], "heading_deg": float(h)} for h in headings]
    sim = client.simulate(gradiometer=true, source=SOURCE, stations=stations, skip_estimates=True)
    cal = client.calibrate(sim.readings_nt, heading_deg=headings, gradiometer=NOMINAL, position_m=[20, 20, 100], source=SOURCE)
    assert cal["model"] == "exact" and cal["converged"]
    assert abs(cal["delta_h_m"] - 0.005) < 1e-8
    # The fitted Δh, put into the gradiometer, makes the nonlinear fit exact again.
    fitted = {"half_baseline_m": 0.5, "sensor_offsets_m": [[cal["delta_h_m"], 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]}
    sim_line = client.simulate(gradiometer=true, source=SOURCE, line=LINE)
    fixed = client.localize(sim_line.position_m, sim_line.readings_nt, heading_deg=sim_line.heading_deg,
                            gradiometer=fitted, method="nonlinear", background="none")
    assert np.max(np.abs(fixed.source_position_m)) < 1e-4


def _rotation(roll, pitch, heading):
    """R = Rz(heading)·Ry(pitch)·Rx(roll), degrees: gradiometer frame to world."""
    r, p, h = np.radians([roll, pitch, heading])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(h), -np.sin(h), 0], [np.sin(h), np.cos(h), 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_a_magnitude_calibration_says_its_frame_and_is_aligned_before_a_known_background(client):
    earth = np.array([21000.0, 1500.0, -44000.0])
    rng = np.random.default_rng(4)
    attitudes = np.column_stack([rng.uniform(-60, 60, 30), rng.uniform(-60, 60, 30), rng.uniform(-180, 180, 30)])
    # Sensors whose axes are turned 0.2° about x from the gradiometer's: each reads Q·v.
    t = np.radians(0.2)
    q = np.array([[1, 0, 0], [0, np.cos(t), np.sin(t)], [0, -np.sin(t), np.cos(t)]])
    readings = np.array([[q @ _rotation(*a).T @ earth] * 4 for a in attitudes])
    readings += rng.normal(0, 0.01, readings.shape)
    cal = client.calibrate(readings, gradiometer=NOMINAL, model="array", field_magnitude_nt=float(np.linalg.norm(earth)))
    assert cal["gains_frame"] == "sensor_1" and cal["gradiometer"]["gains_frame"] == "sensor_1"
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE, line=LINE, background_nt=earth.tolist(), skip_estimates=True)
    for wire in ("protobuf", "json"):
        with pytest.raises(MagtensorError) as e:
            client.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg, gradiometer=cal["gradiometer"],
                            background={"mode": "known", "field_nt": earth.tolist()}, wire=wire)
        assert e.value.status == 422 and e.value.pointers == ["/gradiometer/gains_frame"]
    aligned = client.calibrate(readings, attitude_deg=attitudes, gradiometer=cal["gradiometer"], model="align",
                               field_nt=earth, noise={"sigma_nt": 0.01})
    assert aligned["gains_frame"] == "gradiometer" and aligned["dof"] == 87
    # The magnitude fit's convention took sensor 1's axes for the gradiometer's; align finds the
    # 0.2° it could not see.
    assert abs(aligned["alignment_deg"][0] + 0.2) < 1e-3, aligned["alignment_deg"]
    np.testing.assert_allclose(np.array(aligned["gradiometer"]["sensor_gains"][0]), q, atol=2e-6)


def test_a_background_must_be_named_and_a_known_one_is_subtracted(client):
    earth = [21000.0, 1500.0, -44000.0]
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE, line=LINE, background_nt=earth, skip_estimates=True)
    anomaly = client.simulate(gradiometer=NOMINAL, source=SOURCE, line=LINE, skip_estimates=True)
    for wire in ("protobuf", "json"):
        # Silence is refused, naming the field; said, the field is subtracted and Euler is exact.
        with pytest.raises(MagtensorError) as e:
            client.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg, gradiometer=NOMINAL, wire=wire)
        assert e.value.status == 422 and e.value.pointers == ["/background"]
        est = client.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg, gradiometer=NOMINAL,
                              background={"mode": "known", "field_nt": earth}, wire=wire)
        # The field subtracted, the estimates are those of the anomaly alone.
        plain = client.localize(anomaly.position_m, anomaly.readings_nt, heading_deg=anomaly.heading_deg,
                                gradiometer=NOMINAL, background="none", wire=wire)
        np.testing.assert_allclose(est.source_position_m, plain.source_position_m, atol=1e-6)
        # Taken for anomaly only, the Earth's field throws Euler kilometres off.
        off = client.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg, gradiometer=NOMINAL,
                              background="none", wire=wire)
        assert np.median(np.linalg.norm(off.source_position_m, axis=1)) > 100.0
        # ... and the answer says so; the anomaly alone draws no warning.
        assert len(off.warnings) == 1 and "Earth-sized" in off.warnings[0], off.warnings
        assert plain.warnings == [] and est.warnings == []


def test_euler_window_finds_the_source_and_the_earth_s_field_on_both_wires(client):
    earth = [21000.0, 1500.0, -44000.0]
    line = {"start_m": [-300, 20, 100], "end_m": [300, 20, 100], "points": 61}
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE, line=line, background_nt=earth, skip_estimates=True)
    answers = [
        client.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg, gradiometer=NOMINAL,
                        method="euler_window", line=np.zeros(61), time_s=np.arange(61.0), wire=wire)
        for wire in ("protobuf", "json")
    ]
    for est in answers:
        middle = slice(10, 51)
        assert np.all(est.status[middle] == "ok")
        assert np.max(np.linalg.norm(est.source_position_m[middle], axis=1)) < 0.05
        assert np.max(np.abs(est.background_nt[middle] - earth)) < 0.05
        assert est.drift_nt_per_s is not None and np.max(np.abs(est.drift_nt_per_s[middle])) < 1e-3
        assert np.all(est.window_samples > 0)
    np.testing.assert_array_equal(answers[0].source_position_m, answers[1].source_position_m)


def test_window_gives_chi2_and_calls_two_sources_inconsistent_on_both_wires(client):
    earth = [21000.0, 1500.0, -44000.0]
    line = {"start_m": [-300, 20, 100], "end_m": [300, 20, 100], "points": 61}
    second = {"position_m": [40, -10, -20], "moment_am2": [-2e7, 3e7, 1e7]}
    noise = {"sigma_nt": 0.01, "seed": 3}
    for sources, want in (([SOURCE], "ok"), ([SOURCE, second], "inconsistent")):
        sim = client.simulate(gradiometer=NOMINAL, sources=sources, line=line, background_nt=earth,
                              noise=noise, skip_estimates=True)
        answers = [
            client.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg, gradiometer=NOMINAL,
                            method="window", window={"samples": 21},
                            background={"mode": "estimate", "drift": "constant"}, sigma_nt=0.01, wire=wire)
            for wire in ("protobuf", "json")
        ]
        for est in answers:
            middle = slice(25, 36)
            assert np.all(est.status[middle] == want), est.status[middle]
            assert np.all(est.dof[middle] == 12 * 21 - 9)
            if want == "ok":
                assert np.all(est.p_value[middle] > 1e-3)
            else:
                assert np.all(est.chi2[middle] > 10 * est.dof[middle])
        np.testing.assert_array_equal(answers[0].chi2, answers[1].chi2)


def test_simulate_gives_a_survey_s_lines_times_and_reported_attitudes(client):
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE,
                          lines={"start_m": [-300, 20, 100], "end_m": [300, 20, 100], "count": 2,
                                 "spacing_m": 40, "points": 31},
                          speed_m_s=5.0, background_nt=[21000, 1500, -44000],
                          background_drift_nt_per_s=[0.2, 0, -0.1],
                          noise={"sigma_nt": 0.01, "attitude_sigma_deg": 0.005, "seed": 4},
                          method="window")
    assert list(sim.line) == [0] * 31 + [1] * 31
    np.testing.assert_allclose(sim.time_s[:31], np.arange(31) * 4.0)
    np.testing.assert_allclose(sim.position_m[31:, 1], 60.0)
    assert sim.true_attitude_deg is not None
    turn = sim.attitude_deg - sim.true_attitude_deg
    assert 0.002 < np.sqrt(np.mean(turn ** 2)) < 0.01
    est = sim.estimates
    assert est.background_nt is not None and est.drift_nt_per_s is not None
    middle = slice(10, 21)
    assert np.all(est.status[middle] == "ok")
    assert np.all(sim.location_error_m[middle] < 0.1)
    # The same samples, sent to localize as a pipeline would, give the same estimates.
    again = client.localize(sim.position_m, sim.readings_nt, attitude_deg=sim.attitude_deg, gradiometer=NOMINAL,
                            method="window", line=sim.line.astype(float), time_s=sim.time_s,
                            noise={"sigma_nt": 0.01, "attitude_sigma_deg": 0.005})
    np.testing.assert_allclose(again.source_position_m, est.source_position_m, rtol=0, atol=1e-9)


def test_targets_lists_every_simulated_source_on_both_wires(client):
    import json

    survey = json.loads((HERE.parents[2] / "examples" / "survey.json").read_text())
    sim = client.simulate(**survey)
    noise = {"sigma_nt": 0.05, "sigma_common_nt": 0.1, "attitude_sigma_deg": 0.005}
    lists = [
        client.targets(sim.position_m, sim.readings_nt, attitude_deg=sim.attitude_deg, line=sim.line.astype(float),
                       time_s=sim.time_s, gradiometer=survey["gradiometer"], noise=noise, wire=wire,
                       sensor_height_m=1.5)
        for wire in ("protobuf", "json")
    ]
    pb_list, json_list = lists
    assert len(pb_list) == 3 and np.all(pb_list.ok)
    assert pb_list.summary == json_list.summary
    assert pb_list.summary["samples"] == 427 and pb_list.summary["lines"] == 7
    for name in ("id", "source_position_m", "moment_am2", "depth_below_sensors_m", "depth_below_ground_m",
                 "depth_below_ground_std_m", "moment_magnitude_am2", "moment_magnitude_std_am2",
                 "moment_inclination_deg", "moment_declination_deg", "remanence_angle_deg",
                 "remanence_angle_std_deg", "sphere_radius_m", "ambient_field_nt", "position_std_m",
                 "position_covariance_m2", "snr", "chi2", "dof", "p_value", "samples", "lines", "iterations", "group", "own_chi2",
                 "own_dof", "own_p_value", "own_samples"):
        np.testing.assert_array_equal(getattr(pb_list, name), getattr(json_list, name), err_msg=name)
    # Each true source is one target, within four standard errors on every axis.
    for source in survey["sources"]:
        d = np.linalg.norm(pb_list.source_position_m - source["position_m"], axis=1)
        k = int(np.argmin(d))
        assert np.sum(d < 1.0) == 1
        z = (pb_list.source_position_m[k] - source["position_m"]) / pb_list.position_std_m[k]
        assert np.all(np.abs(z) < 4.0), (source, z)
        # The ground 1.5 m below the sensors (at height 0), the moment's size as numpy gives it.
        ground = (-1.5 - source["position_m"][2] - pb_list.depth_below_ground_m[k]) / pb_list.depth_below_ground_std_m[k]
        assert abs(ground) < 4.0, (source, ground)
        assert abs(pb_list.moment_magnitude_am2[k] - np.linalg.norm(pb_list.moment_am2[k])) < 1e-9
    # The survey moved onto UTM 33N's central meridian at 52° N (15° E, where grid north is true
    # north): both wires give the same places, at 52° N, 15° E.
    utm = sim.position_m + np.array([500000.0, 5761038.2, 0.0])
    placed = [
        client.targets(utm, sim.readings_nt, attitude_deg=sim.attitude_deg, line=sim.line.astype(float),
                       time_s=sim.time_s, gradiometer=survey["gradiometer"], noise=noise, wire=wire,
                       crs="EPSG:32633")
        for wire in ("protobuf", "json")
    ]
    assert placed[0].summary == placed[1].summary and placed[0].summary["crs"] == "EPSG:32633"
    for name in ("easting_m", "northing_m", "easting_std_m", "northing_std_m", "lat_deg", "lon_deg"):
        np.testing.assert_array_equal(getattr(placed[0], name), getattr(placed[1], name), err_msg=name)
    assert np.all(np.abs(placed[0].lat_deg - 52.0) < 0.01) and np.all(np.abs(placed[0].lon_deg - 15.0) < 0.01)
    # Detection needs the noise model: refused naming it.
    with pytest.raises(MagtensorError) as e:
        client.targets(sim.position_m, sim.readings_nt, attitude_deg=sim.attitude_deg, gradiometer=survey["gradiometer"])
    assert e.value.pointers == ["/noise"]


def test_a_refused_request_raises_with_the_problem_s_pointers(client):
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE, line=LINE, skip_estimates=True)
    with pytest.raises(MagtensorError) as e:
        client.localize(sim.position_m, sim.readings_nt, gradiometer={"half_baseline_m": -1.0}, background="none")
    assert e.value.status == 422
    assert e.value.title == "invalid localize request"
    assert e.value.pointers == ["/gradiometer/half_baseline_m"]
    bad = sim.readings_nt.copy()
    bad[17, 1, 2] = np.nan
    # Sample 17, sensor 2, z: 17 × 12 + 1 × 3 + 2.
    with pytest.raises(MagtensorError) as e:
        client.localize(sim.position_m, bad, gradiometer=NOMINAL, background="none")
    assert e.value.status == 422
    assert e.value.pointers == ["/sample_columns/readings_nt/209"], e.value.errors
    # JSON has no NaN: the client says so instead of sending what the service cannot parse.
    with pytest.raises(ValueError, match="NaN"):
        client.localize(sim.position_m, bad, gradiometer=NOMINAL, background="none", wire="json")


def test_the_stream_raises_for_a_bad_batch_and_for_a_bad_config(client):
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE, line=LINE, skip_estimates=True)
    bad = sim.readings_nt[:10].copy()
    bad[3, 0, 0] = np.inf
    batches = [(sim.position_m[:20], sim.readings_nt[:20]), (sim.position_m[:10], bad)]
    answers = client.localize_stream(batches, gradiometer=NOMINAL, background="none")
    first = next(answers)
    assert len(first) == 20
    with pytest.raises(StreamBatchError) as e:
        next(answers)
    assert e.value.first_index == 20
    # Sample 3 of the batch, sensor 1, x: 3 × 12.
    assert e.value.pointers == ["/samples/columns/readings_nt/36"], e.value.errors
    with pytest.raises(MagtensorError) as e:
        list(client.localize_stream(batches[:1], gradiometer={"half_baseline_m": 1e9}, background="none"))
    assert e.value.status == "INVALID_ARGUMENT"
    assert "/config/gradiometer/half_baseline_m" in e.value.pointers, e.value.errors


def test_shapes_are_checked_before_sending(client):
    with pytest.raises(ValueError, match="readings_nt"):
        client.localize(np.zeros((5, 3)), np.zeros((5, 4, 2)), gradiometer=NOMINAL, background="none")
    with pytest.raises(ValueError, match="not both"):
        client.localize(np.zeros((1, 3)), np.zeros((1, 4, 3)), heading_deg=0.0, attitude_deg=[[0, 0, 0]], gradiometer=NOMINAL, background="none")
    # Readings (n, 4, 3) transposed to (n, 3, 4) hold as many numbers, and are refused by name.
    readings = np.arange(5 * 12, dtype=float).reshape(5, 4, 3)
    with pytest.raises(ValueError, match=r"readings_nt: shape \(5, 3, 4\)"):
        client.localize(np.zeros((5, 3)), readings.transpose(0, 2, 1), gradiometer=NOMINAL, background="none")
    with pytest.raises(ValueError, match="position_m"):
        client.localize(np.zeros((5, 2)), readings, gradiometer=NOMINAL, background="none")
    with pytest.raises(ValueError, match="readings_nt: 4 samples, position_m has 5"):
        client.localize(np.zeros((5, 3)), readings[:4], gradiometer=NOMINAL, background="none")
    with pytest.raises(ValueError, match="heading_deg: 3 headings for 5 samples"):
        client.localize(np.zeros((5, 3)), readings, heading_deg=np.zeros(3), gradiometer=NOMINAL, background="none")
    with pytest.raises(ValueError, match="attitude_deg"):
        client.localize(np.zeros((5, 3)), readings, attitude_deg=np.zeros((5, 2)), gradiometer=NOMINAL, background="none")
    with pytest.raises(ValueError, match="readings_nt"):
        client.calibrate(readings.transpose(0, 2, 1), gradiometer=NOMINAL, heading_deg=np.zeros(5))
    # (n, 12) rows are the (n, 4, 3) readings flattened: both are taken.
    flat = client.localize(np.zeros((5, 3)) + [0, 0, 100], readings.reshape(5, 12), gradiometer=NOMINAL, background="none")
    full = client.localize(np.zeros((5, 3)) + [0, 0, 100], readings, gradiometer=NOMINAL, background="none")
    np.testing.assert_array_equal(flat.source_position_m, full.source_position_m)


def test_a_large_job_goes_as_columns(client):
    n = 100_000
    sim = client.simulate(gradiometer=NOMINAL, source=SOURCE, line={**LINE, "points": 1000}, skip_estimates=True)
    reps = n // len(sim)
    pos = np.tile(sim.position_m, (reps, 1))
    readings = np.tile(sim.readings_nt, (reps, 1, 1))
    est = client.localize(pos, readings, gradiometer=NOMINAL, background="none")
    assert len(est) == n and np.all(est.status == "ok")
    # Every copy of a sample gets the same estimate (a sample's bits never depend on its batch).
    np.testing.assert_array_equal(est.source_position_m[:1000], est.source_position_m[-1000:])
    assert np.max(np.linalg.norm(est.source_position_m, axis=1)) < 2.0


def test_the_generated_modules_match_the_proto():
    out = subprocess.run([sys.executable, str(HERE.parent / "generate_stubs.py"), "--check"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_the_readme_example_runs(server_url, tmp_path):
    text = (HERE.parent / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "no python block in README.md"
    env = {**os.environ, "MAGTENSOR_URL": server_url, "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", blocks[0]], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    png = tmp_path / "survey.png"
    assert png.exists() and png.stat().st_size > 10_000
    # Not blank: the picture has many colours.
    import matplotlib.image

    pixels = matplotlib.image.imread(png)
    assert len(np.unique(pixels.reshape(-1, pixels.shape[-1]), axis=0)) > 50
    assert "max location error" in out.stdout


def test_the_project_readme_s_python_examples_run(server_url, tmp_path):
    """Every Python block of the project's README (the client, and gRPC with grpcio) runs
    against the server and prints what it promises."""
    text = (HERE.parents[2] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 4, "the README has a client, a real survey, a target list and a grpcio example"
    host = server_url.split("://", 1)[1]
    # The blocks run from the repository's root, where examples/ is.
    (tmp_path / "examples").mkdir()
    survey_json = (HERE.parents[2] / "examples" / "survey.json").read_text()
    (tmp_path / "examples" / "survey.json").write_text(survey_json)
    outputs = []
    for block in blocks:
        code = block.replace("http://localhost:8080", server_url).replace('"localhost:8080"', repr(host))
        out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        outputs.append(out.stdout)
    assert "ok" in outputs[0]
    # A real survey: window over the source, ok, within 4 of its σ of the origin, with the
    # drifting Earth's field at the sample's time (30 s) and its drift, and a p-value.
    first, second = outputs[1].strip().split("\n")
    status, rest = first.split(" ", 1)
    assert status == "ok", outputs[1]
    number = r"-?[0-9.]+(?:e[-+]?[0-9]+)?"
    numbers = [float(x) for x in re.findall(number, rest)]
    position, std = numbers[0:3], numbers[3:6]
    assert all(abs(p) < 4 * s and s < 0.1 for p, s in zip(position, std)), outputs[1]
    numbers = [float(x) for x in re.findall(number, second)]
    background, drift, p_value = numbers[0:3], numbers[3:6], numbers[6]
    field = [21000.0 + 0.5 * 30, 1500.0 - 0.2 * 30, -44000.0 + 0.3 * 30]
    assert max(abs(b - e) for b, e in zip(background, field)) < 1.0, outputs[1]
    assert max(abs(d - e) for d, e in zip(drift, [0.5, -0.2, 0.3])) < 0.1, outputs[1]
    assert 1e-3 <= p_value <= 1.0, outputs[1]
    # A target list: three ok targets, each within four standard errors of a simulated source,
    # and the summary of 427 samples on 7 lines.
    import ast
    import json

    sources = [s["position_m"] for s in json.loads(survey_json)["sources"]]
    *rows, summary = outputs[2].strip().split("\n")
    assert len(rows) == 3, outputs[2]
    for row in rows:
        numbers = [float(x) for x in re.findall(number, row.split("ok", 1)[1])]
        position, std = numbers[0:3], numbers[3:6]
        near = [s for s in sources if all(abs(p - q) < 4 * max(e, 1e-3) for p, q, e in zip(position, s, std))]
        assert " ok " in row and len(near) == 1, outputs[2]
    summary = ast.literal_eval(summary)
    assert summary["samples"] == 427 and summary["lines"] == 7 and summary["targets"] == 3, outputs[2]
    # The grpcio example: the one sample's estimate, ok, within a millimetre of the origin.
    status, _, rest = outputs[3].partition(" ")
    assert status == "ESTIMATE_STATUS_OK", outputs[3]
    coords = [float(x) for x in re.findall(r"[xyz]: (-?[0-9.e-]+)", rest)]
    assert len(coords) == 3 and max(abs(c) for c in coords) < 1e-3, rest


def test_the_navigation_errors_reach_both_wires_and_widen_the_errors(client):
    import json

    survey = json.loads((HERE.parents[2] / "examples" / "survey.json").read_text())
    sim = client.simulate(**survey)
    noise = {"sigma_nt": 0.05, "sigma_common_nt": 0.1, "attitude_sigma_deg": 0.005,
             "position_sigma_m": [0.02, 0.02, 0.03], "position_correlation_s": 200.0,
             "heading_bias_sigma_deg": 0.05}
    pb_list, json_list = (
        client.targets(sim.position_m, sim.readings_nt, attitude_deg=sim.attitude_deg, line=sim.line.astype(float),
                       time_s=sim.time_s, gradiometer=survey["gradiometer"], noise=noise, wire=wire,
                       sensor_height_m=1.5)
        for wire in ("protobuf", "json")
    )
    assert len(pb_list) == 3
    np.testing.assert_array_equal(pb_list.position_std_m, json_list.position_std_m)
    # A correlation ten times a line's pass: the error is mostly one shift of each window.
    assert np.all(pb_list.position_std_m[:, :2] > 0.015) and np.all(pb_list.position_std_m[:, 2] > 0.02)


def test_a_lag_is_estimated_on_both_wires(client):
    """Lines flown both ways with the readings taken 0.1 s before their stamps: both wires
    estimate the same lag, within three of its standard errors of the truth."""
    import json

    survey = json.loads((HERE.parents[2] / "examples" / "survey.json").read_text())
    stations = []
    for l in range(7):
        for k in range(61):
            x, heading = (-60.0 + 2.0 * k, 0.0) if l % 2 == 0 else (60.0 - 2.0 * k, 180.0)
            stations.append({"position_m": [x, -15.0 + 5.0 * l, 0.0], "attitude_deg": [1.0, -2.0, heading]})
    del survey["lines"]
    survey["stations"] = stations
    survey["noise"]["lag_s"] = 0.1
    sim = client.simulate(**survey)
    line = np.repeat(np.arange(7.0), 61)
    noise = {"sigma_nt": 0.05, "sigma_common_nt": 0.1, "attitude_sigma_deg": 0.005}
    lists = [
        client.targets(sim.position_m, sim.readings_nt, attitude_deg=sim.attitude_deg, line=line,
                       time_s=sim.time_s, gradiometer=survey["gradiometer"], noise=noise,
                       lag={"mode": "estimate"}, wire=wire)
        for wire in ("protobuf", "json")
    ]
    assert len(lists[0]) == 3
    assert lists[0].summary["lag_s"] == lists[1].summary["lag_s"]
    lag, std = lists[0].summary["lag_s"], lists[0].summary["lag_std_s"]
    assert 0 < std and abs(lag - 0.1) < 3 * std, (lag, std)


def test_a_geosoft_xyz_file_reads_as_the_arrays_it_was_written_from(client, tmp_path):
    """The README's survey written by the test as Geosoft XYZ (Line rows, a comment between
    lines, the header the CSV's names) reads back to its arrays exactly, and gives the target
    list the arrays give; a dummy is refused with its line and column."""
    import json

    from magtensor_client import read_xyz

    survey = json.loads((HERE.parents[2] / "examples" / "survey.json").read_text())
    sim = client.simulate(**survey)
    names = ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "heading_deg"]
    names += [f"s{k}_{a}_nt" for k in range(1, 5) for a in "xyz"] + ["time_s"]
    text = ["/ written by the test", "/ " + " ".join(names)]
    last = None
    for i in range(len(sim.position_m)):
        if sim.line[i] != last:
            last = sim.line[i]
            text += ["", "/ a line", f"Line {int(last)}"]
        values = [*sim.position_m[i], *sim.attitude_deg[i], *sim.readings_nt[i].ravel(), sim.time_s[i]]
        text.append("  ".join(repr(float(v)) for v in values))
    path = tmp_path / "survey.xyz"
    path.write_text("\n".join(text) + "\n")
    read = read_xyz(path)
    for name, want in (("position_m", sim.position_m), ("attitude_deg", sim.attitude_deg),
                       ("readings_nt", sim.readings_nt), ("time_s", sim.time_s), ("line", sim.line.astype(float))):
        np.testing.assert_array_equal(read[name], want, err_msg=name)
    noise = {"sigma_nt": 0.05, "sigma_common_nt": 0.1, "attitude_sigma_deg": 0.005}
    from_xyz = client.targets(**read, gradiometer=survey["gradiometer"], noise=noise)
    from_arrays = client.targets(sim.position_m, sim.readings_nt, attitude_deg=sim.attitude_deg,
                                 line=sim.line.astype(float), time_s=sim.time_s,
                                 gradiometer=survey["gradiometer"], noise=noise)
    np.testing.assert_array_equal(from_xyz.source_position_m, from_arrays.source_position_m)
    assert len(from_xyz) == 3
    broken = text[:]
    cells = broken[6].split()
    cells[7] = "*"
    broken[6] = " ".join(cells)
    path.write_text("\n".join(broken) + "\n")
    with pytest.raises(ValueError, match=r"line 7: column 8 \(s1_y_nt\) is \*"):
        read_xyz(path)
