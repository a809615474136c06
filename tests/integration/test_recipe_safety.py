"""A recipe writes only inside its output folder, whatever it says (hostile recipes)."""

from __future__ import annotations

from pathlib import Path

import pytest

THROTTLE = 'command = "calibrate-throttle"\ninputs = { data = "{datasets}/bench/throttle_sweep.csv"'

HOSTILE = {
    "params name with ..": ('[recipe]\nname = "t"\nparams = "../../escaped.params.toml"\n[[steps]]\n' + THROTTLE + " }\n", "plain name"),
    "absolute params name": ('[recipe]\nname = "t"\nparams = "{outside}/escaped.params.toml"\n[[steps]]\n' + THROTTLE + " }\n", "plain name"),
    "step name with ..": ('[recipe]\nname = "t"\n[[steps]]\nname = "../../x"\n' + THROTTLE + " }\n", "plain name"),
    "absolute step name": ('[recipe]\nname = "t"\n[[steps]]\nname = "{outside}/x"\n' + THROTTLE + " }\n", "plain name"),
    "recipe name with ..": ('[recipe]\nname = "../../n"\n[[steps]]\n' + THROTTLE + " }\n", "plain name"),
    "plot outside": ('[recipe]\nname = "t"\n[[steps]]\n' + THROTTLE + ', plot = "{out}/../../outside.png" }\n', "outside the output folder"),
    "preset forced outside": ('[recipe]\nname = "t"\n[[steps]]\ncommand = "params preset"\n'
                              'inputs = { name = "test-bench", output = "{out}/../../f.toml", force = true }\n', "outside the output folder"),
    "params file given outside": ('[recipe]\nname = "t"\n[[steps]]\n' + THROTTLE + ', params = "{outside}/elsewhere.toml" }\n', "outside the output folder"),
    "recipe runs a recipe": ('[recipe]\nname = "t"\n[[steps]]\ncommand = "recipe run"\n', "unknown command 'recipe run'"),
    "binary": ("\x00\x01\x02", "not"),
    "deeply nested": ("a = " + "[" * 5000 + "]" * 5000 + "\n", "recipe"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_recipes_are_refused_before_anything_is_written(cli, tmp_path, case):
    body, message = HOSTILE[case]
    # an absolute path outside the output folder, inside this test's own folder (watched below)
    body = body.replace("{outside}", (tmp_path / "outside").as_posix())
    recipe = tmp_path / "work" / "deep" / "r.toml"
    recipe.parent.mkdir(parents=True)
    recipe.write_text(body, encoding="utf-8")
    before = sorted(p for p in tmp_path.rglob("*"))
    for verb in ("check", "run"):
        args = ["recipe", verb, recipe] + (["--out", tmp_path / "work" / "deep" / "out"] if verb == "run" else [])
        code, _, err = cli(*args)
        assert code == 2, (case, verb, err)
        assert len(err.strip().splitlines()) == 1 and message in err, (case, err)
    after = sorted(p for p in tmp_path.rglob("*"))
    assert after == before, set(after) - set(before)


def test_out_that_is_a_file_is_refused(cli, tmp_path):
    target = tmp_path / "out"
    target.write_text("keep me")
    code, _, err = cli("recipe", "run", Path(__file__).resolve().parents[2] / "recipes" / "quick.toml", "--out", target)
    assert code == 2 and "not a folder" in err and target.read_text() == "keep me"
