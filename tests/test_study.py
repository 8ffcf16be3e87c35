"""The paper study end to end: report, figures, and the trends it must show."""

import json

import energyfn
from energyfn.present.study import all_gfl_case, paper_study


def test_all_gfl_replacement():
    c = all_gfl_case(energyfn.load_case("ieee14_mixed", "case1"))
    assert c.m == 0 and c.n == 4
    assert [g.bus for g in c.gfl] == [2, 8, 6, 3]
    assert c.gfl[2].KP == c.gfl[0].KP and c.gfl[3].KI == c.gfl[0].KI


def test_paper_study_writes_report_and_figures(tmp_path):
    path = paper_study(tmp_path)
    text = path.read_text()
    for head in ("Tables II-III", "Table IV", "Figs. 6-9", "Figs. 10-11", "Figs. 12-13",
                 "Validation", "Sweeps and optimisation", "Optimisation: maximise"):
        assert head in text
    for png in ("fig6_rmax.png", "fig7_9_phase_and_energy.png", "fig10_mixed_vs_allgfl.png",
                "fig11_mixed_vs_allgfl.png", "fig12_pll_ratio.png", "fig13_pll_energy.png",
                "sweep_D.png", "sweep_lambda.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"
    res = json.loads((tmp_path / "results.json").read_text())
    for fault in ("ug_sag", "bus4_fault"):
        ccts = [v["cct_simulation"] for v in res["table_iv"][fault].values()]
        assert ccts == sorted(ccts) and len(set(ccts)) == 4          # CCT grows with D
        assert res["validation"][fault]["uep"]["false_stable"] == 0
