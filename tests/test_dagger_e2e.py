"""End to end on the tiny pipeline (tests/tiny_project.py): the benchmark's recipe of
on-policy rounds, as DVC runs it: three rounds of DAgger's aggregate (every sample kept,
onpolicy.share a sampling weight), the expert mixed in at beta ** (r - 1), value targets
over a few moves, and a validation room choosing ours."""

import json

import numpy as np
import pytest
import yaml

from .tiny_project import make, repro

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def dagger(tmp_path_factory):
    work = make(tmp_path_factory.mktemp("dagger"), models=["CNN5D"],
                strategies=["BaseGain", "OracleDepth2", "CNN5D", "CNN5D@r1", "CNN5D@r2",
                            "CNN5D@r3"])
    p = yaml.safe_load((work / "params.yaml").read_text())
    p["rooms"].append("room_001")
    p["scenes"]["procedural_rooms"]["room_001"] = {"seed": 1, "shape": "L"}
    p["explore"]["validation_rooms"] = ["room_001"]
    p["onpolicy"].update(rounds={"r1": "r0", "r2": "r1", "r3": "r2"}, aggregate="all",
                         beta=0.5, starts=2, steps=12, warm_start=True,
                         train={"epochs": p["train"]["epochs"] + 1})
    p["train"].update(target="value", value_horizon=3)
    (work / "params.yaml").write_text(yaml.safe_dump(p, sort_keys=False))
    repro(work)
    return work


def _json(work, rel):
    return json.loads((work / rel).read_text())


def test_each_round_aggregates_every_state_and_trains_by_weight(dagger):
    from nbv.learn.mix import gather_onpolicy

    before = 0
    for r in ("r1", "r2", "r3"):
        m = _json(dagger, f"metrics/dataset_onpolicy/{r}.json")
        assert m["onpolicy"]["aggregate"] == "all"
        n_onp = sum(m["onpolicy"]["counts"][s]["onpolicy"] for s in ("train", "val", "test"))
        pool = gather_onpolicy(dagger / "data" / "onpolicy" / r, ("room_000",),
                               42, all_zero="by_value")
        assert n_onp == len(pool) > before  # every state of rounds 1..r, and more each round
        before = n_onp
        t = _json(dagger, f"metrics/train_onpolicy/{r}/metrics.json")
        assert t["sampling"] == "weighted" and t["n_train"] == 200  # max_train_samples draws
        assert t["n_train_pool"] == m["counts"]["train"]["total"]
        assert t["target"] == "value" and 0 < t["value_share_train"] <= 1
        # onpolicy.train and warm_start: the rounds' own budget, each from the round before
        assert t["epochs"] == _json(dagger, "models/CNN5D/metrics.json")["epochs"] + 1
        prev = "r0" if r == "r1" else f"r{int(r[1]) - 1}"
        assert t["warm_start"] == f"models_onpolicy/{prev}/CNN5D/model.pt"


def test_later_rounds_mix_in_the_expert_and_value_their_states(dagger):
    rounds = {r: _json(dagger, f"data/onpolicy/{r}/{r}/summary.json") for r in ("r1", "r2", "r3")}
    assert rounds["r1"]["policies"] == ["OracleDepth2", "CNN5D@r0"] and "beta" not in rounds["r1"]
    assert rounds["r2"]["policies"] == ["CNN5D@r1+OracleDepth2@0.5"]
    assert rounds["r3"]["policies"] == ["CNN5D@r2+OracleDepth2@0.25"]
    assert all(s["value_horizon"] == 3 for s in rounds.values())
    from nbv.learn.onpolicyfile import read_onpolicy

    a, attrs = read_onpolicy(dagger / "data" / "onpolicy" / "r3" / "r3" / "room_000" / "onpolicy.h5")
    assert attrs["value_horizon"] == 3
    np.testing.assert_array_equal(a["values"] == -1, a["gains"] < 0)


def test_ours_is_chosen_on_the_validation_room(dagger):
    q = _json(dagger, "eval/exploration/metrics.json")["quality"]
    v = _json(dagger, "eval/exploration/validation/metrics.json")
    assert q["ours_chosen_on"] == "validation" and q["validation_rooms"] == 1
    assert q["ours"] == v["ranking"][0]["model"] and q["ours"] != "CNN5D"
    assert set(r["model"] for r in v["ranking"]) == {"CNN5D@r1", "CNN5D@r2", "CNN5D@r3"}
