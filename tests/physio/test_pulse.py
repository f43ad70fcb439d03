"""Tests of skinrender.physio.pulse: template, synthesis, HRV/RSA, sine baseline, recordings."""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import load_script

from skinrender.physio import pulse as P
from skinrender.errors import SkinrenderError

REPO = Path(__file__).resolve().parents[2]


def _local_extrema(s):
    ds = np.diff(s)
    maxima = np.flatnonzero((ds[:-1] > 0) & (ds[1:] <= 0)) + 1
    minima = np.flatnonzero((ds[:-1] < 0) & (ds[1:] >= 0)) + 1
    return maxima, minima


# --------------------------------------------------------------------------- template
def test_template_has_systolic_peak_notch_diastolic_peak_in_order():
    phi = (np.arange(4000) + 0.5) / 4000
    s = P.template(phi)
    maxima, minima = _local_extrema(s)
    i_sys = int(np.argmax(s))
    assert i_sys in maxima
    i_notch = minima[minima > i_sys][0]  # first local minimum after the systolic peak
    i_dia = maxima[maxima > i_notch][0]  # first local maximum after the notch
    assert phi[i_sys] < phi[i_notch] < phi[i_dia]
    assert s[i_sys] > s[i_dia] > s[i_notch]
    # a shallow notch, between class 1 (distinct notch) and class 2 (horizontal segment on the downslope) of
    # T. R. Dawber, H. E. Thomas, P. M. McNamara, Angiology 24 (1973) 244-255: the diastolic wave is a shoulder
    # well below the systolic peak and well above the foot (measured: 0.36 of the systolic height)
    foot = float(P.template(np.array([0.0]))[0])
    assert s[i_dia] - foot > 0.3 * (s[i_sys] - foot)
    assert s[i_dia] - foot < 0.8 * (s[i_sys] - foot)
    f = P.template_features()
    assert f["notch_phase"] == pytest.approx(phi[i_notch], abs=1e-3)
    assert f["systolic_peak_phase"] == pytest.approx(phi[i_sys], abs=1e-3)


def test_template_is_a_blood_volume_beat():
    # A blood-volume pulse never dips below its end-diastolic level (the foot) mid-beat: the notch lies above
    # the foot (J. Allen, Physiol. Meas. 28 (2007) R1; M. Elgendi, Curr. Cardiol. Rev. 8 (2012) 14), and the
    # beat's minimum is its foot (phase 0 = 1; 0.02 = the fit script's foot tolerance).
    phi = (np.arange(20000) + 0.5) / 20000
    s = P.template(phi)
    f = P.template_features()
    foot = float(P.template(np.array([0.0]))[0])
    assert f["notch_value"] > foot + 0.5
    u_min = float(phi[np.argmin(s)])
    assert min(u_min, 1.0 - u_min) <= 0.02
    # diastolic run-off: monotonic from the diastolic peak to the next foot (Windkessel; 0.01 std tolerance)
    i_dia = int(round(f["diastolic_peak_phase"] * phi.size))
    tail = s[i_dia: int(0.98 * phi.size)]
    assert np.max(tail - np.minimum.accumulate(tail)) <= 0.01
    # the recording passed the same criterion as recorded, without a sensor correction
    check = P.load_template()["provenance"]["blood_volume_beat_check"]
    assert check["passed"] is True and check["diastolic_re_rise_std"] <= 0.01


def test_template_fundamental_is_its_strongest_harmonic():
    # Measured property of the pulse-oximeter template, |F1|:|F2|:|F3| = 1 : 0.51 : 0.40 (the earlier template
    # from HeartPy's AC-coupled recording had 1 : 0.69 : 0.73 after correction, 1 : 1.0 : 1.1 raw, and rPPG
    # observers read a 60 BPM render of it at 120 BPM): the fundamental dominates every harmonic by 1.6x.
    phi = (np.arange(4096) + 0.5) / 4096
    amp = np.abs(np.fft.rfft(P.template(phi)))
    assert amp[1] > 1.6 * max(amp[2], amp[3], amp[4])


def test_template_is_normalised_and_periodic():
    phi = (np.arange(10000) + 0.5) / 10000
    s = P.template(phi)
    assert s.mean() == pytest.approx(0.0, abs=1e-9)
    assert s.std() == pytest.approx(1.0, abs=1e-9)
    assert P.template(np.array([0.0]))[0] == pytest.approx(P.template(np.array([1.0 - 1e-12]))[0], abs=1e-9)
    assert np.allclose(P.template(phi + 3.0), s)


def test_template_systole_matches_weissler_lvet():
    # Weissler, Harris, Schoenfeld, Circulation 37 (1968) 149: LVET = 413 - 1.7 HR ms (men), 418 - 1.6 HR (women).
    # The PPG foot-to-notch interval approximates LVET (both ends delayed by the same transit time).  Tolerance:
    # 15 % for the regression's scatter and the one-subject template, plus 7 % because the notch is shallow
    # (the ensemble stays within 0.02 std of its notch value over +-0.025 of phase, +-22 ms).  Measured: 362 ms
    # at 68 BPM against 303 ms.
    f = P.template_features()
    hr_ref = 60.0 / f["reference_rr_s"]
    systole_ms = 1000.0 * f["notch_phase"] * f["reference_rr_s"]
    lvet_ms = 0.5 * ((413 - 1.7 * hr_ref) + (418 - 1.6 * hr_ref))
    assert systole_ms == pytest.approx(lvet_ms, rel=0.22)


def test_committed_fit_residual_and_provenance():
    doc = P.load_template()
    prov = doc["provenance"]
    for key in ("source_file", "sampling_rate_hz", "n_beats_used", "fit_residual_rms", "date", "script"):
        assert key in prov
    assert prov["source_file"] == "systole/datasets/ppg.npy"
    assert prov["sampling_rate_hz"] == 75.0
    assert prov["n_beats_used"] >= 200
    c = doc["coefficients"]
    comps = [(d["amplitude"], d["center_phase"], d["width_phase"]) for d in c["components"]]
    ens = np.asarray(doc["ensemble"]["mean"])
    phase = np.arange(ens.size) / ens.size
    rms = float(np.sqrt(np.mean((P.template_model(phase, c["offset"], comps) - ens) ** 2)))
    assert rms == pytest.approx(prov["fit_residual_rms"], abs=2e-3)  # ensemble stored to 4 decimals
    assert rms < 0.1


def _load_fit_script():
    return load_script("fit_pulse_template")


def test_fit_script_reproduces_committed_template():
    pytest.importorskip("heartpy")
    if importlib.util.find_spec("systole") is None:
        pytest.skip("systole (the recording's package) is not installed: pip install --no-deps systole==0.3.1")
    mod = _load_fit_script()
    committed = P.load_template()
    doc = mod.build(committed["provenance"]["date"])
    for new, old in zip(doc["coefficients"]["components"], committed["coefficients"]["components"]):
        assert new["name"] == old["name"]
        for key in ("amplitude", "center_phase", "width_phase"):
            assert new[key] == pytest.approx(old[key], abs=1e-4), (new["name"], key)
    assert doc["coefficients"]["offset"] == pytest.approx(committed["coefficients"]["offset"], abs=1e-4)
    for key in ("n_beats_used", "n_beats_segmented", "source_sha256", "sampling_rate_hz", "rejected",
                "blood_volume_beat_check"):
        assert doc["provenance"][key] == committed["provenance"][key]
    assert doc["provenance"]["fit_residual_rms"] == pytest.approx(committed["provenance"]["fit_residual_rms"],
                                                                 abs=1e-4)
    # The whole document, apart from the recorded library versions: the same keys and text everywhere, and every
    # computed float within 1e-4 of the committed one (a refit on another CPU or BLAS kernel moves the last digit
    # the file records, so no float is compared byte for byte).
    committed_text = (REPO / "skinrender" / "data" / "pulse_template.json").read_text(encoding="utf-8")
    old = json.loads(committed_text)
    old["provenance"]["versions"] = doc["provenance"]["versions"]
    _assert_same_document(json.loads(mod.dumps(doc)), old)


def _assert_same_document(new, old, where="$"):
    """``new`` equals ``old`` in structure, keys, text, integers and booleans; floats agree within 1e-4."""
    if isinstance(old, float) or isinstance(new, float):
        assert isinstance(new, (int, float)) and not isinstance(new, bool), where
        assert new == pytest.approx(old, abs=1e-4), where
    elif isinstance(old, dict):
        assert isinstance(new, dict) and new.keys() == old.keys(), where
        for key in old:
            _assert_same_document(new[key], old[key], f"{where}.{key}")
    elif isinstance(old, list):
        assert isinstance(new, list) and len(new) == len(old), where
        for i, (a, b) in enumerate(zip(new, old)):
            _assert_same_document(a, b, f"{where}[{i}]")
    else:
        assert new == old, where


def test_document_comparison_catches_what_it_must():
    _assert_same_document({"a": [1.0, "x"], "b": 2}, {"a": [1.00005, "x"], "b": 2})
    for new in ({"a": [1.001, "x"], "b": 2}, {"a": [1.0, "y"], "b": 2}, {"a": [1.0, "x"], "b": 3},
                {"a": [1.0], "b": 2}, {"a": [1.0, "x"]}):
        with pytest.raises(AssertionError):
            _assert_same_document(new, {"a": [1.0, "x"], "b": 2})


def test_fit_script_says_how_to_install_the_recording_when_it_is_missing(monkeypatch):
    import importlib.util as iu

    mod = _load_fit_script()
    real = iu.find_spec
    monkeypatch.setattr(iu, "find_spec", lambda name, *a: None if name == "systole" else real(name, *a))
    with pytest.raises(SystemExit, match=r"pip install --no-deps systole==0\.3\.1"):
        mod.load_recording()


# --------------------------------------------------------------------------- synthesis
@pytest.mark.parametrize("hr", [40, 60, 90, 120, 180])
def test_rate_recovered_by_spectrum(hr):
    t = P.frame_times(20.0, 30.0)
    for fn in (P.data_pulse, P.sine_pulse):
        p = fn(t, hr)
        assert p.heart_rate_bpm == hr
        assert abs(P.estimate_heart_rate_bpm(t, p.value) - hr) < 1.0, fn.__name__
        assert np.all(np.isfinite(p.value))


@pytest.mark.parametrize("bad", [39.9, 180.1, 0, -60, float("nan"), float("inf"), "fast", None])
def test_heart_rate_range_errors(bad):
    t = P.frame_times(2.0, 30.0)
    for fn in (P.data_pulse, P.sine_pulse):
        with pytest.raises(SkinrenderError, match="40 (to|and) 180"):
            fn(t, bad)


def test_range_limits_are_inclusive():
    t = P.frame_times(3.0, 30.0)
    assert P.data_pulse(t, P.HR_MIN_BPM).heart_rate_bpm == 40
    assert P.sine_pulse(t, P.HR_MAX_BPM).heart_rate_bpm == 180


def test_seed_reproducibility():
    t = P.frame_times(30.0, 30.0)
    kw = dict(hrv_sd_ms=40.0, respiration_rate_bpm=12.0, rsa_depth=0.05)
    a = P.data_pulse(t, 70.0, seed=3, **kw)
    b = P.data_pulse(t, 70.0, seed=3, **kw)
    c = P.data_pulse(t, 70.0, seed=4, **kw)
    assert np.array_equal(a.value, b.value) and np.array_equal(a.beat_times_s, b.beat_times_s)
    assert not np.allclose(a.beat_times_s[: len(c.beat_times_s)][:5], c.beat_times_s[:5])
    assert np.max(np.abs(a.value - c.value)) > 0.1
    # seed=None with HRV draws a seed and records it, so the pulse can be reproduced
    d = P.data_pulse(t, 70.0, **kw)
    assert isinstance(d.params["seed"], int)
    e = P.data_pulse(t, 70.0, seed=d.params["seed"], **kw)
    assert np.array_equal(d.value, e.value)
    # no variability: deterministic, onsets at k * 60 / HR
    f = P.data_pulse(t, 75.0)
    assert np.allclose(f.beat_times_s, np.arange(len(f.beat_times_s)) * 0.8)


def test_bad_seed():
    with pytest.raises(SkinrenderError, match="seed"):
        P.data_pulse([0.0, 1.0], 60.0, hrv_sd_ms=10.0, seed=-1)
    with pytest.raises(SkinrenderError, match="seed"):
        P.data_pulse([0.0, 1.0], 60.0, hrv_sd_ms=10.0, seed=1.5)


@pytest.mark.parametrize("sd_ms", [20.0, 60.0])
def test_hrv_sets_rr_sd(sd_ms):
    p = P.data_pulse([0.0, 600.0], 60.0, hrv_sd_ms=sd_ms, seed=11)
    rr_ms = 1000.0 * np.diff(p.beat_times_s)
    # ~600 beats: the sample SD is within 3 x SD/sqrt(2n) = 9 % of the requested SD
    assert np.std(rr_ms, ddof=1) == pytest.approx(sd_ms, rel=0.12)
    assert np.mean(rr_ms) == pytest.approx(1000.0, abs=4 * sd_ms / math.sqrt(len(rr_ms)))
    q = P.data_pulse([0.0, 600.0], 60.0)
    assert np.std(np.diff(q.beat_times_s)) < 1e-9


def test_hrv_limit():
    with pytest.raises(SkinrenderError, match="hrv_sd_ms"):
        P.data_pulse([0.0, 1.0], 120.0, hrv_sd_ms=200.0)
    with pytest.raises(SkinrenderError, match="hrv_sd_ms"):
        P.data_pulse([0.0, 1.0], 120.0, hrv_sd_ms=-1.0)


def test_rsa_modulates_rr_at_respiration_frequency():
    hr, resp_bpm, depth = 72.0, 15.0, 0.08
    p = P.data_pulse([0.0, 300.0], hr, respiration_rate_bpm=resp_bpm, rsa_depth=depth)
    on = p.beat_times_s
    rr = np.diff(on)
    # RR series resampled at 4 Hz, spectral peak between 0.05 and 0.6 Hz
    tg = np.arange(on[1], on[-1], 0.25)
    rr_u = np.interp(tg, on[1:], rr)
    rr_u = (rr_u - rr_u.mean()) * np.hanning(tg.size)
    spec = np.abs(np.fft.rfft(rr_u, 1 << 16))
    f = np.fft.rfftfreq(1 << 16, 0.25)
    band = (f > 0.05) & (f < 0.6)
    f_peak = f[band][np.argmax(spec[band])]
    assert f_peak == pytest.approx(resp_bpm / 60.0, abs=0.01)
    # IPFM: HR(t) = HR0 (1 + d sin), so RR swings by about +-d * RR0 and the mean rate stays HR0
    rr0 = 60.0 / hr
    assert (rr.max() - rr.min()) / 2 == pytest.approx(depth * rr0, rel=0.15)
    assert len(rr) / (on[-1] - on[0]) * 60.0 == pytest.approx(hr, abs=0.3)
    # heart rate is fastest (RR shortest) where sin(2 pi f_r t) = 1
    t_mid = 0.5 * (on[1:] + on[:-1])
    r = np.sin(2 * np.pi * resp_bpm / 60.0 * t_mid)
    assert np.corrcoef(rr, r)[0, 1] < -0.9


def test_respiratory_amplitude_modulation():
    resp_bpm = 12.0
    p = P.data_pulse(np.arange(0.0, 60.0, 0.005), 60.0, respiration_rate_bpm=resp_bpm, resp_amplitude_depth=0.3)
    on = p.beat_times_s
    peaks, times = [], []
    for a, b in zip(on[:-1], on[1:]):
        m = (p.t_s >= a) & (p.t_s < b)
        if m.sum() > 10:
            i = np.argmax(p.value[m])
            peaks.append(p.value[m][i])
            times.append(p.t_s[m][i])
    r = np.sin(2 * np.pi * resp_bpm / 60.0 * np.asarray(times))
    assert np.corrcoef(peaks, r)[0, 1] > 0.95


def test_respiration_validation():
    t = [0.0, 1.0]
    with pytest.raises(SkinrenderError, match="respiration_rate_bpm"):
        P.data_pulse(t, 60.0, rsa_depth=0.1)
    with pytest.raises(SkinrenderError, match="half the heart rate"):
        P.data_pulse(t, 40.0, respiration_rate_bpm=25.0, rsa_depth=0.1)
    with pytest.raises(SkinrenderError, match="rsa_depth"):
        P.data_pulse(t, 60.0, respiration_rate_bpm=12.0, rsa_depth=0.6)
    with pytest.raises(SkinrenderError, match="respiration_rate_bpm"):
        P.sine_pulse(t, 60.0, respiration_rate_bpm=2.0, rsa_depth=0.1)


def test_bazett_systole_scaling():
    def foot_to_notch_s(hr, scaling):
        rr = 60.0 / hr
        t = np.linspace(0.0, rr, 20001)[:-1]
        p = P.data_pulse(t, hr, systole_scaling=scaling)
        s = p.value
        i_sys = int(np.argmax(s))
        _, minima = _local_extrema(s)
        return t[minima[minima > i_sys][0]]

    t60, t180 = foot_to_notch_s(60, "bazett"), foot_to_notch_s(180, "bazett")
    # Bazett (1920): systole ~ sqrt(RR): ratio sqrt(1/3) = 0.577
    assert t180 / t60 == pytest.approx(math.sqrt(1.0 / 3.0), rel=0.01)
    n60, n180 = foot_to_notch_s(60, "none"), foot_to_notch_s(180, "none")
    assert n180 / n60 == pytest.approx(1.0 / 3.0, rel=0.01)
    with pytest.raises(SkinrenderError, match="systole_scaling"):
        P.data_pulse([0.0, 1.0], 60.0, systole_scaling="qt")


# --------------------------------------------------------------------------- sine baseline
@pytest.mark.parametrize("hr", [45, 75, 150])
def test_sine_and_data_equal_std_and_dominant_frequency(hr):
    rr = 60.0 / hr
    t = np.arange(0.0, 12 * rr, rr / 400)  # exactly 12 whole beats, densely sampled
    d, s = P.data_pulse(t, hr), P.sine_pulse(t, hr)
    assert np.std(d.value) == pytest.approx(1.0, abs=2e-3)
    assert np.std(s.value) == pytest.approx(1.0, abs=2e-3)
    assert np.mean(d.value) == pytest.approx(0.0, abs=2e-3)
    assert P.estimate_heart_rate_bpm(t, d.value) == pytest.approx(P.estimate_heart_rate_bpm(t, s.value), abs=0.2)
    assert s.params["peak_to_peak"] == pytest.approx(2 * math.sqrt(2), abs=1e-3)
    assert d.params["peak_to_peak"] > 3.0
    # the sine sits on the data waveform's fundamental: its phase maximises the correlation
    c0 = np.corrcoef(d.value, s.value)[0, 1]
    for shift in (-0.05, 0.05):
        s2 = P.sine_pulse(t + shift * rr, hr)
        assert np.corrcoef(d.value, s2.value)[0, 1] < c0
    assert c0 > 0.4


def test_sine_follows_same_beat_times():
    t = P.frame_times(60.0, 30.0)
    kw = dict(hrv_sd_ms=30.0, respiration_rate_bpm=15.0, rsa_depth=0.05, seed=5)
    d = P.data_pulse(t, 80.0, **kw)
    s = P.sine_pulse(t, 80.0, **kw)
    assert np.array_equal(d.beat_times_s, s.beat_times_s)
    s2 = P.sine_pulse(t, 80.0, beat_times_s=d.beat_times_s)
    assert np.allclose(s2.value, s.value)
    # one sine cycle per beat: zero crossings upward = number of beats (+-1 at the ends)
    up = np.sum((s.value[:-1] < 0) & (s.value[1:] >= 0))
    assert abs(up - (len(d.beat_times_s) - 1)) <= 1
    with pytest.raises(SkinrenderError, match="beat_times_s"):
        P.sine_pulse(t, 80.0, beat_times_s=d.beat_times_s[2:])


# --------------------------------------------------------------------------- recordings
def _write_csv(path, t, v, header=("t_s", "value"), delim=",", scale_t=1.0):
    lines = [delim.join(header)] + [f"{a * scale_t:.6f}{delim}{b:.6f}" for a, b in zip(t, v)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_recorded_pulse_retime_70_to_100(tmp_path):
    t_rec = np.arange(0.0, 20.0, 0.01)
    src = P.data_pulse(t_rec, 70.0)
    csv_path = _write_csv(tmp_path / "rec.csv", t_rec, 500 + 40 * src.value)
    t = P.frame_times(20.0, 30.0)
    with pytest.warns(UserWarning, match="retiming it to 100 BPM"):    # 1.43x: more than RETIME_WARN_FACTOR
        p = P.recorded_pulse(csv_path, t, heart_rate_bpm=100.0)
    assert p.kind == "recorded" and p.heart_rate_bpm == 100.0
    assert p.params["recording_rate_bpm_wide_band"] == pytest.approx(70.0, abs=0.5)
    assert P.estimate_heart_rate_bpm(t, p.value) == pytest.approx(100.0, abs=1.0)
    assert np.std(p.value) == pytest.approx(1.0, abs=0.05)
    assert p.params["recording_rate_bpm_beats"] == pytest.approx(70.0, abs=0.5)
    assert np.mean(np.diff(p.beat_times_s)) == pytest.approx(0.6, abs=0.01)
    json.dumps(p.to_dict(), allow_nan=False)
    # without a target: same rate, same shape (frame time 0 = first onset of the recording)
    q = P.recorded_pulse(csv_path, t)
    assert P.estimate_heart_rate_bpm(t, q.value) == pytest.approx(70.0, abs=1.0)
    t0 = q.params["loop_s"][0]
    inside = t + t0 < q.params["loop_s"][1]
    ref = np.interp(t[inside] + t0, t_rec, src.value)
    assert np.corrcoef(q.value[inside], ref)[0, 1] > 0.99


def test_recorded_pulse_loops_and_accepts_header_variants(tmp_path):
    t_rec = np.arange(0.0, 12.0, 1 / 64)
    src = P.data_pulse(t_rec, 90.0)
    path = _write_csv(tmp_path / "rec_ms.csv", t_rec, src.value, header=("Time_ms", "PPG"), delim=";", scale_t=1000.0)
    t = P.frame_times(40.0, 25.0)  # outlasts the 12 s recording: looped at beat onsets
    p = P.make_pulse(str(path), t, None)
    assert p.params["looped"] is True
    assert P.estimate_heart_rate_bpm(t, p.value) == pytest.approx(90.0, abs=1.0)
    # no jump at the loop seams: densely sampled, the steepest step anywhere is no larger than within one loop
    td = np.arange(0.0, 40.0, 0.002)
    dense = P.recorded_pulse(path, td)
    steps = np.abs(np.diff(dense.value))
    first_loop = td[1:] < dense.params["loop_s"][1] - dense.params["loop_s"][0]
    assert steps.max() <= 1.05 * steps[first_loop].max()
    inv = P.recorded_pulse(path, t, invert=True)
    assert inv.params["invert"] is True
    path2 = _write_csv(tmp_path / "rec_bvp.csv", t_rec, src.value, header=("time", "bvp"))
    assert P.recorded_pulse(path2, t).kind == "recorded"


def _bad(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def _good_rows(n=600, fs=50.0, hr=60.0):
    t = np.arange(n) / fs
    return t, np.sin(2 * np.pi * hr / 60.0 * t)


@pytest.mark.parametrize(
    "case, match",
    [
        ("missing", "not found"),
        ("empty", "empty"),
        ("no_time", "no time column"),
        ("no_value", "no value column"),
        ("non_numeric", "non-numeric"),
        ("nan", "NaN"),
        ("non_monotonic", "not strictly increasing"),
        ("duplicate_time", "not strictly increasing"),
        ("too_short", "too short"),
        ("single_row", "too short"),
        ("too_coarse", "Hz"),
        ("constant", "constant"),
        ("short_row", "too few columns"),
        ("rate_out_of_range", "outside"),
    ],
)
def test_bad_csv(tmp_path, case, match):
    t, v = _good_rows()
    rows = [f"{a},{b}" for a, b in zip(t, v)]
    header = "t_s,value"
    if case == "missing":
        path = tmp_path / "nope.csv"
    elif case == "empty":
        path = _bad(tmp_path, "e.csv", "\n# only a comment\n")
    elif case == "no_time":
        path = _bad(tmp_path, "a.csv", "when,value\n" + "\n".join(rows))
    elif case == "no_value":
        path = _bad(tmp_path, "a.csv", "t_s,hr\n" + "\n".join(rows))
    elif case == "non_numeric":
        rows[10] = "0.2,abc"
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(rows))
    elif case == "nan":
        rows[10] = "0.2,nan"
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(rows))
    elif case == "non_monotonic":
        rows[10], rows[11] = rows[11], rows[10]
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(rows))
    elif case == "duplicate_time":
        rows[11] = rows[10]
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(rows))
    elif case == "too_short":
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(rows[:100]))  # 2 s
    elif case == "single_row":
        path = _bad(tmp_path, "a.csv", header + "\n" + rows[0])
    elif case == "too_coarse":
        tc = np.arange(0.0, 10.0, 0.2)  # 5 Hz
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(f"{a},{math.sin(a)}" for a in tc))
    elif case == "constant":
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(f"{a},1.0" for a in t))
    elif case == "short_row":
        rows[5] = "0.1"
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(rows))
    elif case == "rate_out_of_range":
        tt = np.arange(0.0, 30.0, 0.02)
        path = _bad(tmp_path, "a.csv", header + "\n" + "\n".join(
            f"{a},{math.sin(2 * math.pi * 0.5 * a)}" for a in tt))  # 30 BPM
    with pytest.raises(SkinrenderError, match=match):
        P.recorded_pulse(path, P.frame_times(5.0, 30.0))


def _sine_csv(path, bpm, seconds=10.0, rate_hz=50.0, gap_at_s=None, gap_s=30.0):
    t = np.arange(0.0, seconds, 1.0 / rate_hz)
    if gap_at_s is not None:
        t = np.concatenate([t[t < gap_at_s], t[t >= gap_at_s] + gap_s])
    return _write_csv(path, t, np.sin(2 * np.pi * bpm / 60.0 * t))


@pytest.mark.parametrize("bpm", [300.0, 200.0, 25.0])
def test_recording_outside_the_range_is_measured_not_folded(tmp_path, bpm):
    """A 300 BPM recording read in the 40-180 BPM band looks like 150 BPM (its subharmonic): the wide band finds it."""
    path = _sine_csv(tmp_path / "r.csv", bpm, seconds=20.0)
    with pytest.raises(SkinrenderError, match=f"beats at {bpm:.1f} BPM"):
        P.recorded_pulse(path, P.frame_times(5.0, 30.0), heart_rate_bpm=72.0)


def test_recording_rate_in_band_with_harmonics(tmp_path):
    """The wide band does not mistake a pulse's 2nd harmonic (0.51 of the fundamental) for its rate."""
    t = np.arange(0.0, 20.0, 0.02)
    path = _write_csv(tmp_path / "r.csv", t, P.data_pulse(t, 170.0).value)
    p = P.recorded_pulse(path, P.frame_times(5.0, 30.0))
    assert p.heart_rate_bpm == pytest.approx(170.0, abs=1.0)
    assert p.params["recording_rate_bpm_wide_band"] == pytest.approx(170.0, abs=1.0)


@pytest.mark.parametrize("gap_s, refused", [(30.0, True), (0.2, True), (0.1, False)])
def test_recording_gaps(tmp_path, gap_s, refused):
    path = _sine_csv(tmp_path / "g.csv", 70.0, seconds=20.0, gap_at_s=5.0, gap_s=gap_s)
    if refused:
        with pytest.raises(SkinrenderError, match="gap of"):
            P.recorded_pulse(path, P.frame_times(5.0, 30.0))
    else:  # one dropped sample at 50 Hz (0.12 s): interpolated
        assert P.recorded_pulse(path, P.frame_times(5.0, 30.0)).kind == "recorded"


def test_small_retiming_is_not_warned(tmp_path, recwarn):
    path = _sine_csv(tmp_path / "r.csv", 70.0, seconds=20.0)
    P.recorded_pulse(path, P.frame_times(5.0, 30.0), heart_rate_bpm=75.0)
    assert not [w for w in recwarn if "retiming" in str(w.message)]


# --------------------------------------------------------------------------- sampling and length
@pytest.mark.parametrize("bpm, fps, ok", [
    (180, 12.01, True), (180, 12.0, False), (180, 4, False), (72, 4.81, True), (72, 4.8, False), (40, 30, True),
])
def test_nyquist_rule(bpm, fps, ok):
    """2 x 2 x f_HR < fps: the pulse's 2nd harmonic below fps / 2."""
    if ok:
        assert P.check_sampling(bpm, fps) == bpm
    else:
        with pytest.raises(SkinrenderError, match="Nyquist"):
            P.check_sampling(bpm, fps)


def test_nyquist_rule_matches_the_template():
    """The rule's reason: the template's 2nd harmonic is 0.51 of the fundamental, larger than any above it but
    the 3rd, whose alias stays above the fundamental when the 2nd is below Nyquist."""
    u = (np.arange(4096) + 0.5) / 4096
    c = np.abs(np.fft.rfft(P.template(u)))[1:6]
    assert c[1] / c[0] == pytest.approx(0.51, abs=0.01)
    assert P.NYQUIST_HARMONIC == 2
    # aliasing at 4 fps: a 180 BPM data pulse sampled there shows 60 BPM
    t = P.frame_times(60.0, 4.0)
    alias = P.data_pulse(np.arange(0.0, 60.0, 1 / 4.0), 180.0).value
    amp = np.abs(np.fft.rfft(alias - alias.mean()))
    assert np.fft.rfftfreq(len(t), 1 / 4.0)[np.argmax(amp)] * 60 == pytest.approx(60.0, abs=1.0)


@pytest.mark.parametrize("value, match", [(float("nan"), "--bpm"), (500, "--bpm"), (20, "40")])
def test_sampling_rate_range_names_the_option(value, match):
    with pytest.raises(SkinrenderError, match=match):
        P.check_sampling(value, 30.0)
    with pytest.raises(SkinrenderError, match="--fps"):
        P.check_sampling(72, float("nan"))


def test_clip_length_bounds():
    assert P.clip_frame_count(10, 30) == 300 == len(P.frame_times(10, 30))
    with pytest.raises(SkinrenderError, match="--duration"):
        P.clip_frame_count(1e9, 10)
    with pytest.raises(SkinrenderError, match="--fps"):
        P.clip_frame_count(10, float("inf"))
    assert P.check_frame_count(P.MAX_FRAMES) == P.MAX_FRAMES
    with pytest.raises(SkinrenderError, match="--frames"):
        P.check_frame_count(P.MAX_FRAMES + 1)


def test_recorded_target_rate_validated(tmp_path):
    t, v = _good_rows()
    path = _write_csv(tmp_path / "ok.csv", t, v)
    with pytest.raises(SkinrenderError, match="40 to 180"):
        P.recorded_pulse(path, P.frame_times(5.0, 30.0), heart_rate_bpm=250.0)


# --------------------------------------------------------------------------- API bits
def test_make_pulse_dispatch(tmp_path):
    t = P.frame_times(5.0, 30.0)
    assert P.make_pulse("data", t, 60.0).kind == "data"
    assert P.make_pulse("SINE", t, 60.0, hrv_sd_ms=10.0, seed=1).kind == "sine"
    with pytest.raises(SkinrenderError, match="waveform"):
        P.make_pulse("triangle", t, 60.0)
    with pytest.raises(SkinrenderError, match="heart_rate_bpm"):
        P.make_pulse("data", t, None)
    with pytest.raises(SkinrenderError, match="bad option"):
        P.make_pulse("data", t, 60.0, colour="red")
    with pytest.raises(SkinrenderError, match="not found"):
        P.make_pulse(tmp_path / "missing.csv", t, 60.0)


def test_frame_times():
    assert len(P.frame_times(1.0, 30.0)) == 30
    assert len(P.frame_times(1.01, 30.0)) == 31
    assert np.allclose(np.diff(P.frame_times(2.0, 24.0)), 1 / 24)
    for bad in [(0.0, 30.0), (-1.0, 30.0), (1.0, 0.0), (1.0, float("nan")), ("x", 30.0)]:
        with pytest.raises(SkinrenderError, match="> 0"):
            P.frame_times(*bad)


def test_pulse_to_dict_is_json_and_round_trips():
    p = P.data_pulse(P.frame_times(4.0, 30.0), 66.0, hrv_sd_ms=20.0, respiration_rate_bpm=12.0, rsa_depth=0.05,
                     seed=2)
    text = json.dumps(p.to_dict(), allow_nan=False)
    q = P.Pulse.from_dict(json.loads(text))
    assert np.array_equal(q.value, p.value) and np.array_equal(q.beat_times_s, p.beat_times_s)
    assert q.params == p.params and q.kind == "data"
    with pytest.raises(ValueError):
        p.value[0] = 1.0  # read-only arrays


def test_estimate_handles_weak_fundamental():
    t = P.frame_times(30.0, 30.0)
    f0 = 50.0 / 60.0
    x = 1.0 * np.sin(2 * np.pi * f0 * t) + 1.2 * np.sin(4 * np.pi * f0 * t + 1) + 1.3 * np.sin(6 * np.pi * f0 * t)
    assert P.estimate_heart_rate_bpm(t, x) == pytest.approx(50.0, abs=0.5)
    with pytest.raises(SkinrenderError, match="at least"):
        P.estimate_heart_rate_bpm(t[:30], x[:30])
