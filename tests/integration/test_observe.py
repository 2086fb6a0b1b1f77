"""Observability that names combinations (issue 11 point 6): the real
`fkfd --check` on generated plants whose null spaces are known, against a
numpy reference written on its own: the stacked dense design of every
block's states and the calibration over a window (measurement rows, and
dynamics rows s_t - A s_(t-1)), its null space by SVD, projected onto the
calibration.  The combinations fkfd names must span exactly that space;
for the simple plants the sentences themselves are asserted.  Nothing
here listens or connects: --check only reads the file."""

import re
import subprocess

import numpy as np

import plantrun as pr

BLOCK = 0.1
TERMS = ("bias", "drift", "gain")


def conf_text(states, sensors, A=None, poll=BLOCK):
    """states: [(name, initial, process_noise)]; sensors: [(name, {state:
    coef}, {term: prior sigma} or "ref")]"""
    st = ['{ name = "%s"; unit = "degC"; initial = %r; process_noise = %r; }' % s for s in states]
    se = []
    for i, (name, h, terms) in enumerate(sensors):
        meas = " ".join("%s = %r;" % kv for kv in h.items())
        kind = ("reference = true;" if terms == "ref" else
                " ".join("%s = %r;" % kv for kv in terms.items()))
        se.append('{ name = "%s"; link = "a"; address = %d; sigma = 1.0; unit = "degC"; '
                  'measures = { %s }; %s }' % (name, 2 * i, meas, kind))
    more = []
    if A is not None:
        more.append("dynamics = [%s];" % ", ".join(repr(float(x)) for x in np.ravel(A)))
    links = ['{ name = "a"; type = "tcp"; port = 1; poll_period = %r; }' % poll]
    return pr.fkfdrun.config_text(st, links, se, 1502, more=more)


def check(tmp_path, text):
    path = tmp_path / "o.conf"
    path.write_text(text)
    r = subprocess.run([pr.need(pr.FKFD), "-c", str(path), "--check"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    # every warning about what can be determined, without "FILE:LINE: KEY: "
    warnings = [re.sub(r"^warning: [^:]+:\d+: [^:]+: ", "", line) for line in r.stdout.splitlines()
                if line.startswith("warning: ") and "determined" in line]
    return warnings, r.stdout


def columns(sensors):
    """(sensor, term) of every calibration column, in fkfd's order"""
    return [(name, t) for name, _, terms in sensors if terms != "ref"
            for t in TERMS if t in terms]


def parse_combination(text, index):
    """'A - 0.5 B + 2 C' -> vector"""
    v = np.zeros(len(index))
    tokens = text.split()
    sign, weight = 1.0, 1.0
    for tok in tokens:
        if tok in "+-":
            sign = 1.0 if tok == "+" else -1.0
        elif re.fullmatch(r"[0-9.eE+-]+", tok):
            weight = float(tok)
        else:
            v[index[tok]] += sign * weight
            sign, weight = 1.0, 1.0
    return v


def named(warnings, cols):
    """The combinations fkfd says cannot be determined, as vectors."""
    index = {"%s.%s" % c: j for j, c in enumerate(cols)}
    out = []
    for w in warnings:
        m = re.fullmatch(r"(\S+) cannot be determined: it stays at its prior sigma .*", w)
        if m:
            out.append(parse_combination(m.group(1), index))
            continue
        m = re.fullmatch(r"(.+): only their (difference|differences|sum) can be determined; "
                         r"their (common offset|difference) stays at its prior", w)
        if m:
            names = re.split(r", | and ", m.group(1))
            v = np.zeros(len(cols))
            for a, n in enumerate(names):
                v[index[n]] = -1.0 if m.group(2) == "sum" and a else 1.0
            out.append(v)
            continue
        m = re.fullmatch(r"(.+): this combination cannot be determined; it stays at its prior"
                         r"( \(one of \d+ that share terms\))?", w)
        assert m, w
        out.append(parse_combination(m.group(1), index))
    return np.array(out).reshape(len(out), len(cols))


def reference_null(states, sensors, A=None, blocks=None, seed=5):
    """Null space of the calibration: the stacked design over `blocks`
    blocks (states of every block, then c), by SVD; its c-part's span."""
    n = len(states)
    names = [s[0] for s in states]
    A = np.eye(n) if A is None else np.asarray(A, float).reshape(n, n)
    cols = columns(sensors)
    m = len(cols)
    T = blocks or 3 * (n + 4)
    rng = np.random.default_rng(seed)
    # a nominal trajectory: the gain's coefficient h s
    traj = [np.array([s[1] for s in states], float)]
    for _ in range(T - 1):
        traj.append(A @ traj[-1] + np.array([s[2] for s in states]) * np.sqrt(BLOCK)
                    * rng.uniform(-1, 1, n))
    rows = []
    for t in range(T):
        for name, hd, terms in sensors:
            h = np.array([hd.get(k, 0.0) for k in names])
            r = np.zeros(n * T + m)
            r[n * t:n * t + n] = h
            for j, (sn, term) in enumerate(cols):
                if sn == name:
                    r[n * T + j] = {"bias": 1.0, "drift": (t + 1) * BLOCK,
                                    "gain": h @ traj[t]}[term]
            rows.append(r)
    for t in range(1, T):
        for i in range(n):
            r = np.zeros(n * T + m)
            r[n * t + i] = 1.0
            r[n * (t - 1):n * t] -= A[i]
            rows.append(r)
    D = np.array(rows)
    scale = np.linalg.norm(D, axis=0)
    scale[scale == 0] = 1.0
    u, s, vt = np.linalg.svd(D / scale)
    null = vt[np.sum(s > 1e-9 * s[0]):].T / scale[:, None]
    if null.shape[1] == 0:
        return np.zeros((m, 0))
    c = null[n * T:]
    if c.size == 0:
        return np.zeros((m, 0))
    uc, sc, _ = np.linalg.svd(c, full_matrices=False)
    return uc[:, sc > 1e-7 * max(sc.max(), 1e-300)] if sc.size and sc.max() > 1e-9 else \
        np.zeros((m, 0))


def assert_same_span(got, ref):
    """rows of got span exactly the columns of ref"""
    k = ref.shape[1]
    assert got.shape[0] == k, (got, ref)
    if k == 0:
        return
    for v in got:
        v = v / np.linalg.norm(v)
        assert np.linalg.norm(v - ref @ (ref.T @ v)) < 1e-6, (v, ref)
    q, _ = np.linalg.qr(got.T)
    assert np.linalg.norm(ref - q @ (q.T @ ref)) < 1e-6, (got, ref)


def run_case(tmp_path, states, sensors, A=None, poll=BLOCK):
    warnings, out = check(tmp_path, conf_text(states, sensors, A, poll))
    got = named(warnings, columns(sensors))
    assert_same_span(got, reference_null(states, sensors, A))
    # the summary counts what the warnings name (16 slots at most)
    summary = [ln for ln in out.splitlines() if ln.startswith("observability: ")]
    assert len(summary) == 1, out
    if not columns(sensors):
        assert summary[0] == "observability: no calibration terms (references only)", out
    elif not got.shape[0]:
        assert summary[0] == "observability: every calibration term can be determined from the " \
                             "data", out
    else:
        refs = ", ".join(s[0] for s in sensors if s[2] == "ref") or "none"
        assert summary[0] == ("observability: %d combination%s of calibration terms cannot be "
                              "determined (named in the warnings); references (reference = "
                              "true): %s" % (got.shape[0], "s" if got.shape[0] > 1 else "",
                                             refs)), out
    return warnings


X = [("x", 20.0, 0.01)]
BIAS = {"bias": 0.5}


def test_two_sensors_without_reference_only_their_difference(tmp_path):
    w = run_case(tmp_path, X, [("TT1", {"x": 1.0}, BIAS), ("TT2", {"x": 1.0}, BIAS)])
    assert w == ["TT1.bias and TT2.bias: only their difference can be determined; their common "
                 "offset stays at its prior"], w


def test_with_a_reference_everything_is_determined(tmp_path):
    w = run_case(tmp_path, X, [("TT1", {"x": 1.0}, BIAS), ("TT2", {"x": 1.0}, BIAS),
                               ("TR", {"x": 1.0}, "ref")])
    assert w == [], w


def test_a_sensor_alone_on_its_state_names_its_prior(tmp_path):
    w = run_case(tmp_path, [("x", 20.0, 0.01), ("y", 0.0, 0.01)],
                 [("TT1", {"x": 1.0}, BIAS), ("TR", {"x": 1.0}, "ref"),
                  ("TT3", {"y": 1.0}, BIAS)])
    assert w == ["TT3.bias cannot be determined: it stays at its prior sigma 0.5 degC"], w


def test_determined_through_dynamics_coupling(tmp_path):
    # x2 follows x1 (first-order lag); x1 is referenced, TT2 sees only x2:
    # the old check (blocks without dynamics) warned, the filter pins the
    # bias down (its sd falls far below the prior)
    A = [[1.0, 0.0], [0.1, 0.9]]
    w = run_case(tmp_path, [("x1", 20.0, 0.01), ("x2", 20.0, 0.01)],
                 [("TR", {"x1": 1.0}, "ref"), ("TT2", {"x2": 1.0}, BIAS)], A)
    assert w == [], w


def test_bias_and_drift_with_another_sensor(tmp_path):
    # TT1's drift is seen against TT2 (which has none); the common offset is not
    w = run_case(tmp_path, X, [("TT1", {"x": 1.0}, {"bias": 0.5, "drift": 0.001}),
                               ("TT2", {"x": 1.0}, BIAS)])
    assert w == ["TT1.bias and TT2.bias: only their difference can be determined; their common "
                 "offset stays at its prior"], w


def test_drift_separates_from_a_ramping_state(tmp_path):
    # position and velocity, the velocity referenced: the position's bias is
    # free, its drift is not (a drift would look like a velocity)
    A = [[1.0, BLOCK], [0.0, 1.0]]
    w = run_case(tmp_path, [("pos", 0.0, 0.01), ("vel", 1.0, 0.01)],
                 [("PT", {"pos": 1.0}, {"bias": 0.5, "drift": 0.001}),
                  ("VR", {"vel": 1.0}, "ref")], A)
    assert w == ["PT.bias cannot be determined: it stays at its prior sigma 0.5 degC"], w
    # with nothing referenced, neither is determined
    w = run_case(tmp_path, [("pos", 0.0, 0.01), ("vel", 1.0, 0.01)],
                 [("PT", {"pos": 1.0}, {"bias": 0.5, "drift": 0.001})], A)
    assert sorted(w) == ["PT.bias cannot be determined: it stays at its prior sigma 0.5 degC",
                         "PT.drift cannot be determined: it stays at its prior sigma 0.001 "
                         "degC/s"], w


def test_three_sensors_on_two_states(tmp_path):
    three = [("S1", {"a": 1.0}, BIAS), ("S2", {"b": 1.0}, BIAS),
             ("S3", {"a": 1.0, "b": 1.0}, BIAS)]
    ab = [("a", 0.0, 0.01), ("b", 0.0, 0.01)]
    # no reference: two combinations of three biases (one cluster)
    w = run_case(tmp_path, ab, three)
    assert len(w) == 2 and all(x.endswith("(one of 2 that share terms)") for x in w), w
    # a reference on a: only S2 and S3 share an offset
    w = run_case(tmp_path, ab, three + [("R", {"a": 1.0}, "ref")])
    assert w == ["S2.bias and S3.bias: only their difference can be determined; their common "
                 "offset stays at its prior"], w
    # weights that are not 1: S3 reads 2 a - b
    w = run_case(tmp_path, ab, [("S1", {"a": 1.0}, BIAS), ("S3", {"a": 2.0, "b": -1.0}, BIAS),
                                ("R", {"b": 1.0}, "ref")])
    assert w == ["S1.bias + 2 S3.bias: this combination cannot be determined; it stays at "
                 "its prior"], w


def test_gain(tmp_path):
    # a moving state against a reference: bias and gain both determined
    w = run_case(tmp_path, X, [("G", {"x": 1.0}, {"bias": 0.5, "gain": 0.01}),
                               ("R", {"x": 1.0}, "ref")])
    assert w == [], w
    # a constant state at 50: a gain error looks like a bias of 50 x gain
    w = run_case(tmp_path, [("x", 50.0, 0.0)],
                 [("G", {"x": 1.0}, {"bias": 0.5, "gain": 0.01}), ("R", {"x": 1.0}, "ref")])
    assert w == ["G.bias - 0.02 G.gain: this combination cannot be determined; it stays at its "
                 "prior"], w
    # without a reference, on a moving state: the gain is seen against the
    # bias-free sensor TT2, the offsets are not
    w = run_case(tmp_path, X, [("G", {"x": 1.0}, {"bias": 0.5, "gain": 0.01}),
                               ("TT2", {"x": 1.0}, BIAS)])
    assert len(w) == 1, w


def test_slow_sensors_and_a_larger_plant(tmp_path):
    # samples every 3 blocks; five states in a chain, references at both ends
    n = 5
    A = np.eye(n)
    for i in range(1, n):
        A[i, i - 1], A[i, i] = 0.2, 0.8
    states = [("x%d" % i, 10.0, 0.01) for i in range(n)]
    sensors = [("R0", {"x0": 1.0}, "ref")]
    sensors += [("S%d" % i, {"x%d" % i: 1.0}, {"bias": 0.5, "drift": 0.001}) for i in range(n)]
    sensors += [("P%d" % i, {"x%d" % i: 1.0, "x%d" % (i + 1): -1.0}, {"bias": 0.5, "gain": 0.01})
                for i in range(n - 1)]
    w = run_case(tmp_path, states, sensors, A, poll=3 * BLOCK)
    assert w == [], w
    # no dynamics coupling: x1..x4 float free with their sensors
    w = run_case(tmp_path, states, sensors, None, poll=3 * BLOCK)
    assert len(w) >= 1, w


def random_plant(rng):
    n = int(rng.integers(1, 4))
    states = [("x%d" % i, float(rng.choice([0.0, 5.0])), float(rng.choice([0.0, 0.01, 0.01])))
              for i in range(n)]
    kind = rng.integers(0, 3)
    A = np.eye(n)
    if kind == 1 and n > 1:
        A[1, 0], A[1, 1] = 0.3, 0.7          # x1 follows x0
    elif kind == 2 and n > 1:
        A[0, 1] = BLOCK                        # x0 ramps with x1
    sensors = []
    for i in range(int(rng.integers(1, 5))):
        h = {}
        for k in rng.choice(n, size=int(rng.integers(1, n + 1)), replace=False):
            h["x%d" % k] = float(rng.choice([1.0, -1.0, 2.0]))
        if rng.uniform() < 0.25:
            terms = "ref"
        else:
            terms = {t: sd for t, sd in (("bias", 0.5), ("drift", 0.001), ("gain", 0.01))
                     if rng.uniform() < 0.5} or {"bias": 0.5}
        sensors.append(("S%d" % i, h, terms))
    return states, sensors, A


def test_random_plants_match_the_reference(tmp_path):
    seed = 20261215
    rng = np.random.default_rng(seed)
    for case in range(40):
        states, sensors, A = random_plant(rng)
        if len(states) == 1 and all(s[2] == 0.0 for s in states):
            states = [(states[0][0], states[0][1], 0.01)]
        # every block, or slower than the block (a sample every 2.5 or 7 blocks)
        poll = float(rng.choice([BLOCK, 0.25, 0.7]))
        try:
            run_case(tmp_path, states, sensors, A, poll)
        except AssertionError:
            print("seed %d case %d: %r %r %r poll %g" % (seed, case, states, sensors,
                                                         A.tolist(), poll))
            raise


def replay_final(tmp_path, states, sensors, A, truth_bias, blocks=600, seed=3):
    """The real filter on simulated samples (fixed seed): the last row of
    the replay's output (sd of every bias)."""
    import csv
    conf = tmp_path / "r.conf"
    conf.write_text(conf_text(states, sensors, A))
    names = [s[0] for s in states]
    A = np.eye(len(states)) if A is None else np.asarray(A, float)
    rng = np.random.default_rng(seed)
    x = np.array([s[1] for s in states], float)
    lines = ["time,sensor,value"]
    for k in range(blocks):
        # a process that moves (a slow sine on the first state) plus its noise
        x = A @ x + 0.01 * np.sqrt(BLOCK) * rng.standard_normal(len(x))
        x[0] += 0.05 * np.sin(k / 20.0)
        for name, hd, _ in sensors:
            h = np.array([hd.get(n, 0.0) for n in names])
            lines.append("%.3f,%s,%.9f" % (BLOCK * k + BLOCK / 2, name,
                                          h @ x + truth_bias.get(name, 0.0)
                                          + rng.standard_normal()))
    src = tmp_path / "r.csv"
    src.write_text("\n".join(lines) + "\n")
    out = tmp_path / "r.out.csv"
    r = subprocess.run([pr.need(pr.FKFD), "-c", str(conf), "--replay", str(src), "--output",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == blocks, len(rows)
    return rows[-1]


def test_the_filter_agrees(tmp_path):
    """What the check says, against the real filter over 600 blocks (60 s,
    one window): a term it does not name has its sd fall far below the
    prior 0.5; a named common offset keeps each bias at its share of the
    prior (0.5 / sqrt 2 once the difference is known)."""
    # the false warning: determined through the dynamics
    A = [[1.0, 0.0], [0.1, 0.9]]
    states = [("x1", 20.0, 0.01), ("x2", 20.0, 0.01)]
    sensors = [("TR", {"x1": 1.0}, "ref"), ("TT2", {"x2": 1.0}, BIAS)]
    assert check(tmp_path, conf_text(states, sensors, A))[0] == []
    last = replay_final(tmp_path, states, sensors, A, {"TT2": 0.3})
    assert float(last["TT2.bias.sd"]) < 0.1, last
    # two sensors, no reference: their common offset is never determined
    sensors = [("TT1", {"x": 1.0}, BIAS), ("TT2", {"x": 1.0}, BIAS)]
    assert len(check(tmp_path, conf_text(X, sensors))[0]) == 1
    last = replay_final(tmp_path, X, sensors, None, {"TT1": 0.3, "TT2": -0.2})
    for s in ("TT1", "TT2"):
        assert float(last[s + ".bias.sd"]) > 0.5 / np.sqrt(2) * 0.99, last
    # the same with a reference: both determined
    sensors.append(("TR", {"x": 1.0}, "ref"))
    assert check(tmp_path, conf_text(X, sensors))[0] == []
    last = replay_final(tmp_path, X, sensors, None, {"TT1": 0.3, "TT2": -0.2})
    for s in ("TT1", "TT2"):
        assert float(last[s + ".bias.sd"]) < 0.1, last
