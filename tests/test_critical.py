"""UEPs, the dOmega minimum and V_cr against the paper's Tables II-III (NOTES 6-7)."""

import numpy as np
import pytest

import energyfn
from energyfn.analysis.critical import closest_uep, find_equilibria
from energyfn.analysis.energy import energy_function
from energyfn.analysis.equilibria import wrap
from energyfn.errors import Status

TABLE_III_VCR = {"case1": 7.877, "case2": 9.535, "case3": 7.596}
TABLE_II_UEP = {"case1": (-0.3388, -0.5111, -0.8277, -2.6713),
                "case2": (-0.2673, -0.1372, -0.4191, -2.6754),
                "case3": (-0.4039, -0.9801, -1.0559, -2.7227)}


def test_exhaustive_finds_all_16_equilibria(model1, sep1):
    eqs = find_equilibria(model1, sep1, exhaustive=True)
    assert len(eqs) == 16
    keys = [wrap(q.delta) for q in eqs]
    for i in range(16):
        for j in range(i + 1, 16):
            assert np.max(np.abs(wrap(keys[i] - keys[j]))) > 1e-6      # distinct modulo 2 pi
    for q in eqs:
        r = np.asarray(model1.eq_residual(q.delta, sep1.p, sep1.iref, sep1.net)[0]).ravel()
        assert np.max(np.abs(r)) < 1e-10
        f = model1.eval_f(q.eq.x, sep1.p, sep1.iref, sep1.net)
        assert np.max(np.abs(f)) < 1e-8
        assert np.max(np.abs(q.delta - sep1.delta)) <= np.pi + 1e-9      # copy nearest the SEP
    assert sum(q.type == 0 for q in eqs) == 1
    # NOTES 7: the two lowest-energy UEPs are GFL PLL flips outside Omega
    ueps = [q for q in eqs if q.type >= 1]
    assert not ueps[0].in_omega and not ueps[1].in_omega


@pytest.mark.parametrize("variant", sorted(TABLE_III_VCR))
def test_vcr_against_table_III(variant):
    model = energyfn.build_model(energyfn.load_case("ieee14_mixed", variant))
    sep = energyfn.find_sep(model)
    ce = energyfn.critical_energy(model, sep, boundary=True, energy=energy_function(model, sep, kind="paper"))
    # the selected UEP is the GFM2 flip, type 1, inside Omega
    assert ce.uep.type == 1 and ce.uep.in_omega
    assert abs(ce.uep.delta[3] - (-2.7)) < 0.1
    assert abs(ce.uep.delta[3] - TABLE_II_UEP[variant][3]) < 0.1
    assert abs(ce.value - TABLE_III_VCR[variant]) / TABLE_III_VCR[variant] < 0.03
    # NOTES 6: the boundary candidate is far lower and is the active one of eq. (39)
    assert ce.V_boundary is not None and ce.V_boundary < ce.V_uep
    assert ce.active == "boundary"
    lam = np.linalg.eigvalsh(energy_function(model, sep, kind="paper").M(ce.boundary_point))
    assert abs(lam[0]) < 1e-6
    assert np.max(np.abs(ce.boundary_point - sep.delta)) <= np.pi + 1e-9
    assert ce.boundary.status is Status.ok               # a certified IPOPT optimum
    ce_min = energyfn.critical_energy(model, sep, "min", equilibria=ce.equilibria, energy=energy_function(model, sep, kind="paper"))
    assert ce_min.value == pytest.approx(ce.V_boundary, rel=1e-6)


def test_boundary_minimum_is_not_beaten_by_sampling(model1, sep1):
    """Random boundary points (a scalar ray bisection written here, independent of the
    batched one in energyfn) never have lower V."""

    def ray_boundary(E, ds, d, samples=200):
        d = d / np.linalg.norm(d)
        ts = np.linspace(0, np.pi, samples + 1)
        for a, b in zip(ts[:-1], ts[1:]):
            if E.lambda_min(ds + b * d) <= 0:
                for _ in range(50):
                    c = 0.5 * (a + b)
                    a, b = (c, b) if E.lambda_min(ds + c * d) > 0 else (a, c)
                return ds + a * d
        return None

    E = energy_function(model1, sep1, kind="paper")
    with pytest.warns(UserWarning):
        ce = energyfn.critical_energy(model1, sep1, equilibria=[], energy=energy_function(model1, sep1, kind="paper"))
    rng = np.random.default_rng(7)
    vals = []
    for d in rng.normal(size=(60, 4)):
        b = ray_boundary(E, sep1.delta, d)
        if b is not None:
            vals.append(E.V_delta(b))
    assert vals and min(vals) >= ce.V_boundary - 1e-6


def test_selection_rules(model1, sep1):
    eqs = find_equilibria(model1, sep1)
    a = closest_uep(eqs, sep1, "lowest_type1_in_omega")
    b = closest_uep(eqs, sep1, "lowest_type1")
    c = closest_uep(eqs, sep1, "nearest")
    assert a.in_omega and a.type == 1
    assert b.V <= a.V and not b.in_omega
    dist = lambda q: np.linalg.norm(wrap(q.delta - sep1.delta))  # noqa: E731
    assert all(dist(c) <= dist(q) for q in eqs if q.type >= 1)
    with pytest.raises(energyfn.ParameterError):
        closest_uep(eqs, sep1, "bogus")


def test_no_uep_satisfying_rule_falls_back_with_warning(model1, sep1):
    eqs = [q for q in find_equilibria(model1, sep1) if not q.in_omega or q.type == 0]
    with pytest.warns(UserWarning, match="falls back"):
        ce = energyfn.critical_energy(model1, sep1, equilibria=eqs, energy=energy_function(model1, sep1, kind="paper"))
    assert ce.V_uep is None and ce.value == ce.V_boundary


def test_sep_outside_omega_gives_no_certificate(model1):
    p = model1.params({"gfl.KP": [20.0, 25.0]})               # lambda = 1, far above (49)
    sep = energyfn.find_sep(model1, p=p, require_stable=False)
    ce = energyfn.critical_energy(model1, sep, energy=energy_function(model1, sep, kind="paper"))
    assert ce.value is None and not ce.certified
    assert any("outside Omega" in m for m in ce.messages)


@pytest.mark.parametrize("name", ["ieee14_mixed", "ieee9_mixed"])
def test_default_search_finds_every_type1_uep_in_omega_of_a_multistart(name):
    """The default (polynomial) seeds find every type-1 UEP inside Omega that a 3,000-start
    uniform multistart over the +-pi box finds."""
    from energyfn.analysis.equilibria import search_equilibria

    m = energyfn.build_model(energyfn.load_case(name))
    s = energyfn.find_sep(m)
    E = energy_function(m, s, kind="paper")
    eqs = find_equilibria(m, s, energy=E)
    rng = np.random.default_rng(3)
    ms = search_equilibria(m, s, list(s.delta + rng.uniform(-np.pi, np.pi, (3000, m.N))))
    want = [q.delta for q in ms if q.type == 1 and E.lambda_min(q.delta) > 0]
    have = [q.delta for q in eqs if q.type == 1 and q.in_omega]
    for d in want:
        assert any(np.max(np.abs(wrap(d - h))) < 1e-6 for h in have), d


def test_coherent_seed_reaches_a_coherent_uep():
    """39-bus case: the default search finds the type-1 UEP inside Omega in which every angle
    turned by 2.4-3.3 rad together, in its coherent copy (one common turn, not split into
    +pi and -pi parts), and it is the closest UEP: its V is the lowest of the type-1 UEPs in
    Omega, below the split copy's V computed independently."""
    m = energyfn.build_model(energyfn.load_case("ieee39_inverters"))
    s = energyfn.find_sep(m)
    E = energy_function(m, s, kind="paper")
    eqs = find_equilibria(m, s, energy=E)
    coherent = [q for q in eqs if q.type == 1 and q.in_omega and np.all(q.delta - s.delta > 1.5)]
    assert len(coherent) == 1
    q = coherent[0]
    assert closest_uep(eqs, s) is q
    split = s.delta + wrap(q.delta - s.delta)              # per-angle nearest copy
    assert np.any(np.abs(split - q.delta) > 6)             # the copies differ
    assert E.V_delta(split) > q.V + 10


def test_lazy_classification_selects_the_same_uep(model1, sep1, monkeypatch):
    """Above CLASSIFY_ALL_N inverters only the equilibria the selection rule examines are
    classified; the selected UEP is the one full classification selects."""
    import energyfn.analysis.critical as cr

    full = cr.find_equilibria(model1, sep1)
    want = cr.closest_uep(full, sep1)
    monkeypatch.setattr(cr, "CLASSIFY_ALL_N", 0)
    lazy = cr.find_equilibria(model1, sep1, rule="lowest_type1_in_omega")
    got = cr.closest_uep(lazy, sep1)
    assert np.allclose(got.delta, want.delta) and got.type == want.type == 1
    assert any(q.type == -1 for q in lazy)                   # some were left unclassified
    assert all(q.type == f.type for q, f in zip(lazy, full) if q.type >= 0)
