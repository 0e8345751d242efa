"""Classification beside exploration: the join, Spearman's rho, the compare stage."""

import json

import pytest

from nbv.explore.compare import join, markdown, spearman


def test_spearman_by_hand_and_undefined():
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    # d = ranks differ by (0, 0, 1, -1): rho = 1 - 6 * 2 / (4 * 15) = 0.8
    assert spearman([1, 2, 3, 4], [1, 2, 4, 3]) == pytest.approx(0.8)
    assert spearman([1, 2], [2, 1]) is None
    assert spearman([1, 2, 3], [5, 5, 5]) is None
    # ties share their mean rank: ranks (1, 2, 3.5, 3.5) against (1, 2, 3, 4)
    assert spearman([1, 2, 4, 4], [1, 2, 3, 4]) == pytest.approx(0.9486832980505138)


CLS = {"protocol": {"split_by": "view"},
       "test": {"A": {"f1": 0.5}, "B": {"f1": 0.6}, "C": {"f1": 0.7}, "D": {"skipped": True},
                "E": {"f1": 0.4}},
       "unseen": {"rooms": "r3,morse",
                  "models": {"A": {"f1": 0.30}, "B": {"f1": 0.45, "accuracy": 0.47},
                             "C": {"f1": 0.40}}}}
EXP = {"rooms": ["r3", "morse"],
       "strategies": {"A": {"final_mean": 0.50, "auc_mean": 0.30},
                      "B": {"final_mean": 0.70, "auc_mean": 0.45, "onpolicy_accuracy": 0.31},
                      "C": {"final_mean": 0.60, "auc_mean": 0.50},
                      "D": {"final_mean": 0.90, "auc_mean": 0.90},
                      "Random": {"final_mean": 0.2, "auc_mean": 0.1}}}


def test_join_rows_and_correlations():
    r = join(CLS, EXP)
    # D was skipped, E never explored, Random is no model: neither is a row
    assert sorted(r["models"]) == ["A", "B", "C"]
    assert r["models"]["B"] == {"test_f1": 0.6, "unseen_f1": 0.45, "final": 0.7, "auc": 0.45,
                                "unseen_accuracy": 0.47, "onpolicy_accuracy": 0.31}
    assert r["models"]["A"]["onpolicy_accuracy"] is None
    # unseen F1 order A < C < B is the final-coverage order: rho = 1
    assert r["spearman"]["unseen_f1_vs_final"] == {"rho": 1.0, "n": 3}
    # test F1 order A < B < C against final A < C < B: rho = 0.5
    assert r["spearman"]["test_f1_vs_final"]["rho"] == pytest.approx(0.5)
    assert r["spearman"]["unseen_f1_vs_auc"]["rho"] == pytest.approx(0.5)
    assert r["unseen_rooms"] == "r3,morse" and r["exploration_rooms"] == "r3,morse"
    text = markdown(r)
    assert text.index("| B | 0.450 |") < text.index("| C | 0.400 |") < text.index("| A |")
    assert "| B | 0.450 | 0.600 | 0.700 | 0.450 | 0.470 | 0.310 |" in text
    assert "unseen f1 vs final: rho = 1.000 (n = 3 models)" in text


def test_join_without_unseen_scores():
    r = join({"test": CLS["test"]}, EXP)
    assert r["models"]["A"]["unseen_f1"] is None
    assert r["spearman"]["unseen_f1_vs_final"] == {"rho": None, "n": 0}
    assert "unseen f1 vs final: undefined (n = 0 models)" in markdown(r)


def test_compare_stage(tmp_path):
    import stages.compare as stage

    (tmp_path / "c.json").write_text(json.dumps(CLS))
    (tmp_path / "e.json").write_text(json.dumps(EXP))
    stage.main(["--classification", str(tmp_path / "c.json"), "--exploration",
                str(tmp_path / "e.json"), "--out", str(tmp_path / "out")])
    out = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert out == json.loads(json.dumps(join(CLS, EXP)))
    assert (tmp_path / "out" / "table.md").read_text() == markdown(join(CLS, EXP))
    with pytest.raises(SystemExit, match="missing.json: unreadable metrics"):
        stage.main(["--classification", str(tmp_path / "missing.json"), "--exploration",
                    str(tmp_path / "e.json"), "--out", str(tmp_path / "out2")])
