"""The input screen (seaspline.replay.screen): each rule on a synthetic ping stream, with the
clean stream passing untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seaspline.replay.screen import PingScreen, Screened, ScreenSettings

DT_S = 0.2
SPEED_M_S = 0.5


def _stream(n: int, rng: np.random.Generator) -> list[tuple[float, np.ndarray, float, np.ndarray]]:
    """A vehicle going east at 0.5 m/s over gently varying ground: (t, position, heading, ranges)."""
    out = []
    for i in range(n):
        t = i * DT_S
        pos = np.array([SPEED_M_S * t, 0.0, -50.0])
        ranges = 3.0 + 0.3 * np.sin(0.1 * t + np.arange(4)) + rng.normal(0.0, 0.01, 4)
        out.append((t, pos, 90.0 + 0.5 * math.sin(0.05 * t), ranges))
    return out


def _run(
    screen: PingScreen, stream: list[tuple[float, np.ndarray, float, np.ndarray]], attitude_ok: bool = True
) -> list[Screened | None]:
    return [screen.screen(t, p, h, attitude_ok, r) for t, p, h, r in stream]


def test_a_clean_stream_passes_untouched(rng: np.random.Generator) -> None:
    stream = _stream(600, rng)
    screen = PingScreen()
    out = _run(screen, stream)
    assert screen.log.counts == {}
    for o, (t, p, h, r) in zip(out, stream, strict=True):
        assert o is not None and o.t_s == t and o.heading_deg == h
        assert np.array_equal(o.position_m, p) and np.array_equal(o.ranges_m, r)


def test_duplicates_and_backward_times_are_dropped_and_a_reset_clock_is_rebased(
    rng: np.random.Generator,
) -> None:
    stream = _stream(100, rng)
    t, p, h, r = stream[40]
    faulty = [*stream[:41], (t, p, h, r), (t - 1.0, p, h, r), *stream[41:60]]
    # The clock steps 60 s back for good at ping 60.
    faulty += [(tt - 60.0, pp, hh, rr) for tt, pp, hh, rr in stream[60:]]
    screen = PingScreen()
    out = _run(screen, faulty)
    assert out[41] is None and out[42] is None
    assert screen.log.counts["duplicate_ping"] == 1
    # One glitch plus the first clock_reset_pings - 1 pings after the reset are dropped.
    reset = ScreenSettings().clock_reset_pings
    assert screen.log.counts["time_backwards"] == 1 + reset - 1
    assert screen.log.counts["clock_reset"] == 1
    times = [o.t_s for o in out if o is not None]
    assert np.all(np.diff(times) > 0)
    # After the reset the clock runs on at the stream's own rate, one step after the last good time.
    first_after = next(o for o in out[60 + 2 + reset - 1 :] if o is not None)
    assert first_after.t_s == pytest.approx(stream[59][0] + DT_S)
    assert first_after.after_gap


def test_a_clock_three_years_ahead_is_rebased_and_a_gap_is_logged(rng: np.random.Generator) -> None:
    stream = _stream(100, rng)
    years = 3 * 365.25 * 86400.0
    faulty = stream[:50] + [(t + 30.0, p, h, r) for t, p, h, r in stream[50:70]]
    faulty += [(t + 30.0 + years, p, h, r) for t, p, h, r in stream[70:]]
    screen = PingScreen()
    out = _run(screen, faulty)
    assert screen.log.counts == {"gap": 1, "clock_jump": 1}
    assert out[50] is not None and out[50].after_gap
    assert out[70] is not None and out[70].t_s == pytest.approx(stream[69][0] + 30.0 + DT_S)


def test_non_finite_pose_drops_the_ping(rng: np.random.Generator) -> None:
    stream = _stream(20, rng)
    screen = PingScreen()
    t, p, h, r = stream[10]
    assert screen.screen(t, p, h, True, r) is not None
    assert screen.screen(t + 0.1, p, math.nan, True, r) is None
    assert screen.screen(t + 0.15, np.array([np.nan, 0.0, 0.0]), h, True, r) is None
    assert screen.screen(t + 0.18, p, h, False, r) is None
    assert screen.log.counts == {"pose_nan": 3}


def test_a_navigation_jump_that_returns_cancels_and_one_that_stays_decays(rng: np.random.Generator) -> None:
    stream = _stream(3000, rng)
    jump = np.array([14.0, 14.0, 0.0])
    # 20 m off for 30 s (150 pings), then back.
    faulty = stream[:100] + [(t, p + jump, h, r) for t, p, h, r in stream[100:250]] + stream[250:400]
    screen = PingScreen()
    out = _run(screen, faulty)
    assert screen.log.counts == {"nav_jump": 2}
    track = np.array([o.position_m for o in out if o is not None])
    true = np.array([p for _, p, _, _ in faulty])
    # The screened track is continuous: no step larger than the speed allows.
    assert np.max(np.linalg.norm(np.diff(track, axis=0), axis=1)) < 2 * SPEED_M_S * DT_S + 0.05
    # Back on the navigation once the jump has returned (the decayed part of the correction
    # is left over: 20 m x (1 - exp(-30 / 300)) = 1.9 m, decaying too).
    assert np.linalg.norm(track[-1] - true[-1]) < 2.0
    # A jump that stays is handed over slowly: half of it after tau ln 2.
    screen = PingScreen()
    out = _run(screen, stream[:100] + [(t, p + jump, h, r) for t, p, h, r in stream[100:]])
    tau = ScreenSettings().nav_correction_tau_s
    i = 100 + round(tau * math.log(2) / DT_S)
    o = out[i]
    assert o is not None
    left = np.linalg.norm(stream[i][1] + jump - o.position_m)
    assert left == pytest.approx(0.5 * np.linalg.norm(jump), rel=0.05)


def test_a_first_fix_400_km_off_is_a_navigation_reset_not_a_jump_held_for_the_dive(
    rng: np.random.Generator,
) -> None:
    # The first sample 400 km away (a fuzz case that took a replay past 22 GB): it starts the
    # track, the next nav_reset_pings - 1 pings are dropped, then the map restarts where they
    # agree, and the rest of the dive is the navigation as it is (no correction held).
    stream = _stream(600, rng)
    far = np.array([4.0e5, 4.0e5, 0.0])
    faulty = [(stream[0][0], stream[0][1] + far, stream[0][2], stream[0][3]), *stream[1:]]
    screen = PingScreen()
    out = _run(screen, faulty)
    k = ScreenSettings().nav_reset_pings
    assert screen.log.counts == {"nav_implausible": k - 1, "nav_reset": 1}
    assert out[0] is not None and all(o is None for o in out[1:k])
    reset = out[k]
    assert reset is not None and reset.new_frame and reset.after_gap
    assert not any(o is not None and o.new_frame for o in out[k + 1 :])
    for o, (_, p, _, _) in zip(out[k:], faulty[k:], strict=True):
        assert o is not None and np.allclose(o.position_m, p) and not o.position_correction_m.any()


def test_a_reboot_that_resets_the_clock_and_the_navigation_is_a_navigation_reset(
    rng: np.random.Generator,
) -> None:
    # The clock restarts at 0 and the navigation 400 km away at once (a topside reboot, two logs
    # joined): the clock is re-based and the far place still restarts the map.
    stream = _stream(300, rng)
    far = np.array([4.0e5, 0.0, 0.0])
    rebooted = [(t - 40.0, p + far, h, r) for t, p, h, r in stream[200:]]
    screen = PingScreen()
    out = _run(screen, stream[:200] + rebooted)
    assert screen.log.counts.get("clock_reset") == 1 and screen.log.counts.get("nav_reset") == 1
    after = [o for o in out[200:] if o is not None]
    assert after[0].new_frame and not any(o.new_frame for o in after[1:])
    assert all(
        np.allclose(o.position_m, p + far)
        for o, (_, p, _, _) in zip(after, [x for x in stream[200:]][-len(after) :], strict=True)
    )


def test_a_sparse_fast_log_is_no_navigation_reset(rng: np.random.Generator) -> None:
    # A ping a minute from an AUV at 3 m/s: 180 m between pings is motion, not a reset.
    screen = PingScreen()
    out = [
        screen.screen(60.0 * i, np.array([180.0 * i, 0.0, -50.0]), 90.0, True, np.full(4, 20.0))
        for i in range(30)
    ]
    assert all(o is not None and not o.new_frame for o in out)
    assert "nav_reset" not in screen.log.counts and "nav_implausible" not in screen.log.counts


def test_a_lone_far_ping_is_dropped_and_forgotten(rng: np.random.Generator) -> None:
    stream = _stream(400, rng)
    t, p, h, r = stream[200]
    faulty = [*stream[:200], (t, p + np.array([0.0, 3.0e4, 0.0]), h, r), *stream[201:]]
    screen = PingScreen()
    out = _run(screen, faulty)
    assert screen.log.counts == {"nav_implausible": 1}
    assert out[200] is None
    assert all(o is not None and not o.new_frame and not o.position_correction_m.any() for o in out[201:])


def test_heading_jumps_are_logged_but_not_changed(rng: np.random.Generator) -> None:
    stream = _stream(600, rng)
    faulty = stream[:200] + [(t, p, h + 10.0, r) for t, p, h, r in stream[200:500]] + stream[500:]
    screen = PingScreen()
    out = _run(screen, faulty)
    assert screen.log.counts == {"heading_jump": 2}
    assert all(o is not None and o.heading_deg == h for o, (_, _, h, _) in zip(out, faulty, strict=True))


def test_a_stuck_beam_is_removed_but_a_hovering_vehicle_is_not(rng: np.random.Generator) -> None:
    stream = _stream(600, rng)
    frozen = float(stream[200][3][2])
    faulty = []
    for i, (t, p, h, r) in enumerate(stream):
        r = r.copy()
        if 200 <= i < 500:
            r[2] = frozen
        faulty.append((t, p, h, r))
    screen = PingScreen()
    out = _run(screen, faulty)
    assert screen.log.counts == {"stuck_beam": 1}
    s = ScreenSettings()
    first_removed = 200 + max(math.ceil(s.stuck_s / DT_S), s.stuck_min_pings)
    removed = [i for i, o in enumerate(out) if o is not None and math.isnan(o.ranges_m[2])]
    assert removed == list(range(first_removed, 500))
    # Hovering: every beam constant (to the centimetre) for 60 s, nothing is stuck.
    screen = PingScreen()
    still = np.round(stream[0][3], 2)
    _run(screen, [(t, stream[0][1], 90.0, still) for t, _, _, _ in stream[:300]])
    assert screen.log.counts == {}


def test_short_spikes_are_removed_and_a_real_step_is_taken(rng: np.random.Generator) -> None:
    stream = _stream(400, rng)
    faulty = []
    for i, (t, p, h, r) in enumerate(stream):
        r = r.copy()
        if i in (50, 90, 91):
            r[1] *= 0.4  # fish
        if i >= 200:
            r[0] -= 1.5  # a rock 1.5 m high comes under beam 0 and stays
        faulty.append((t, p, h, r))
    screen = PingScreen()
    out = _run(screen, faulty)
    assert all(o is not None for o in out)
    ranges = np.array([o.ranges_m for o in out if o is not None])
    assert np.isnan(ranges[[50, 90, 91], 1]).all()
    # The step is taken once it fills more than half of the median's window.
    half = ScreenSettings().spike_window // 2 + 1
    assert np.isnan(ranges[200 : 200 + half, 0]).all() and np.isfinite(ranges[200 + half :, 0]).all()
    assert screen.log.counts == {"range_spike": 3 + half}


def test_a_reset_clock_after_a_pause_is_not_a_navigation_jump(rng: np.random.Generator) -> None:
    # The DVL reboots: 30 s without pings while the vehicle moves on, then its clock restarts.
    stream = _stream(600, rng)
    faulty = stream[:100] + [(t - stream[250][0], p, h, r) for t, p, h, r in stream[250:]]
    screen = PingScreen()
    out = _run(screen, faulty)
    assert screen.log.counts.get("nav_jump", 0) == 0 and screen.log.counts["clock_reset"] == 1
    last = out[-1]
    assert last is not None and np.array_equal(last.position_m, stream[-1][1])


def test_zero_ranges_are_no_lock_and_a_dropped_ping_leaves_the_gap_to_the_next(
    rng: np.random.Generator,
) -> None:
    stream = _stream(200, rng)
    faulty = []
    for i, (t, p, h, r) in enumerate(stream):
        r = r.copy()
        if 50 <= i < 100:
            r[0] = 0.0  # a DVL reporting 0 for no lock
        faulty.append((t + (20.0 if i >= 150 else 0.0), p, h, r))
    screen = PingScreen()
    out = [screen.screen(t, p, h, i != 150, r) for i, (t, p, h, r) in enumerate(faulty)]
    assert screen.log.counts == {"pose_nan": 1, "gap": 1}
    assert all(o is not None and math.isnan(o.ranges_m[0]) for o in out[50:100])
    assert out[150] is None and out[151] is not None and out[151].after_gap


def test_unusable_screen_settings_are_refused_with_the_name() -> None:
    from seaspline.errors import SettingsError
    from seaspline.replay.config import RunConfig, with_settings

    for item in ("screen.rate_tau_s=0", "screen.spike_window=0", "screen.nav_correction_tau_s=0"):
        with pytest.raises(SettingsError, match=item.split("=")[0].replace(".", r"\.")):
            with_settings(RunConfig(), [item])
