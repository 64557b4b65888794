"""Gait events and cycles: plate thresholds and Zeni's kinematic events against signals whose
events are known exactly, time normalization against a curve of known cycle, and the walking
trial's plate events against its kinematic ones."""

import numpy as np
import pytest

from gaitjax.cycles import PERCENT, Stride, gait_cycles, kinematic_events, normalize, plate_events, progression, strides

FS = 100.0
T = np.arange(300) / FS  # 3 s


def _force(contacts, t=T, peak=800.0, rise=0.03):
    """Vertical force of trapezoid contacts ``(on, off)``: 0 outside, ramps of `rise` s."""
    f = np.zeros_like(t)
    for on, off in contacts:
        f = np.maximum(f, peak * np.clip(np.minimum(t - on, off - t) / rise, 0, 1))
    return f


def test_plate_events_are_the_threshold_crossings():
    # Contacts start and end on frames, so the sampled ramps are the continuous ones and the
    # crossings, between frames, are exact; one is under way at the start, one at the end.
    contacts = [(-0.2, 0.42), (1.01, 1.67), (2.5, 3.5)]
    events = plate_events(T, _force(contacts), "r", threshold=20.0)
    rise = 0.03 * 20.0 / 800.0  # the ramp reaches 20 N this long after contact
    expected = [
        ("toe_off", 0.42 - rise),
        ("heel_strike", 1.01 + rise),
        ("toe_off", 1.67 - rise),
        ("heel_strike", 2.5 + rise),
    ]
    assert [e.kind for e in events] == [k for k, _ in expected]
    np.testing.assert_allclose([e.time for e in events], [t for _, t in expected], atol=1e-9)
    assert [e.frame for e in events] == [int(round(t * FS)) for _, t in expected]
    assert {e.source for e in events} == {"plate"} and {e.side for e in events} == {"r"}


def test_chatter_about_the_threshold_and_blips_are_not_events():
    f = _force([(1.0, 1.6)])
    f[120:124] = 15.0  # a dip in stance that stays within the hysteresis band: one contact
    f[200:202] = 60.0  # a 20 ms blip in swing: too short to be a contact
    events = plate_events(T, f, "l", threshold=20.0, hysteresis=10.0, min_contact=0.05)
    assert [e.kind for e in events] == ["heel_strike", "toe_off"]
    f[120:124] = 5.0  # now the foot left the plate
    assert len(plate_events(T, f, "l", threshold=20.0, hysteresis=10.0)) == 4


def test_zeni_events_are_the_extremes_of_heel_and_toe_about_the_pelvis():
    # Heel ahead of the pelvis by 0.3 cos(2π (t − t_HS)/1.1): maxima exactly at the heel
    # strikes; the toe behind it with minima at the toe offs. Between frames the parabola
    # through three samples finds them to a small fraction of a frame.
    period, hs, to = 1.1, 0.237, 0.237 + 0.62 * 1.1
    pelvis = np.stack([1.2 * T, np.full_like(T, 0.9), np.zeros_like(T)], axis=1)  # walking along +x
    heel = pelvis + np.stack([0.3 * np.cos(2 * np.pi * (T - hs) / period), -0.85 + 0 * T, 0 * T], axis=1)
    toe = pelvis + np.stack([-0.3 * np.cos(2 * np.pi * (T - to) / period), -0.85 + 0 * T, 0 * T], axis=1)
    events = kinematic_events(T, heel, toe, pelvis, np.array([1.0, 0.0, 0.0]), "r")
    got = {k: [e.time for e in events if e.kind == k] for k in ("heel_strike", "toe_off")}
    np.testing.assert_allclose(got["heel_strike"], [hs, hs + period, hs + 2 * period], atol=0.05 / FS)
    np.testing.assert_allclose(got["toe_off"], [to, to + period], atol=0.05 / FS)


def test_time_normalization_recovers_a_curve_of_known_cycle():
    # y = sin(2π (t − t₀)/τ) sampled at 100 Hz: over the stride [t₀, t₀ + τ] it is sin(2π p/100).
    t0, tau = 0.4137, 1.0831
    y = np.sin(2 * np.pi * (T - t0) / tau)[:, None] * np.array([1.0, -2.0])
    got = normalize(T, y, Stride("r", 1, t0, t0 + tau, None))
    expected = np.sin(2 * np.pi * PERCENT / 100)[:, None] * np.array([1.0, -2.0])
    np.testing.assert_allclose(got, expected, atol=2e-6)  # the spline's interpolation error


def test_strides_pair_heel_strikes_of_one_side_and_find_the_toe_off():
    f = _force([(0.2, 0.85), (1.3, 1.95)])
    found = strides(plate_events(T, f, "r"))
    assert len(found) == 1 and found[0].toe_off is not None
    assert found[0].stance_percent == pytest.approx(100 * (0.85 - 0.2) / 1.1, abs=0.5)
    assert strides(plate_events(T, f, "r"), max_duration=1.0) == []  # implausibly long: no stride


@pytest.mark.slow
def test_walking_trial_plate_and_kinematic_events_agree_within_two_frames():
    from gaitjax.examples import walking_example

    result = walking_example().analyze()
    pelvis = (result.points["hip_r"] + result.points["hip_l"]) / 2
    direction = progression(result.points, ("r", "l"))
    matched = 0
    for side in ("r", "l"):
        plates = plate_events(result.t, result.ground[side][0][:, 1], side)
        kinematic = kinematic_events(
            result.t, result.points[f"heel_{side}"], result.points[f"toe_{side}"], pelvis, direction, side
        )
        for e in plates:
            nearest = min((k for k in kinematic if k.kind == e.kind), key=lambda k: abs(k.time - e.time))
            assert abs(nearest.frame - e.frame) <= 2, (e, nearest)
            matched += 1
    assert matched == 8  # each foot leaves a plate and strikes one twice in the trial
    cycles = gait_cycles(result)
    assert {s.side for s in cycles.strides} == {"r", "l"}
    for s in cycles.strides:
        assert 55 < s.stance_percent < 70  # adult walking: stance ≈ 60 % of the stride
    for side in ("r", "l"):  # the adult plantarflexor peak at push-off, 1.2–2.0 N·m/kg (Winter 2009)
        assert 1.2 < cycles.mean_sd(side, "ankle_plantarflexor_moment_per_kg")[0].max() < 2.0
