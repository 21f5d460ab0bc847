"""mock-view on bad input: the flag or the file is named, exit 2, before anything is rendered."""

from __future__ import annotations

import pytest

from sim.view import main


@pytest.mark.parametrize(("argv", "message"), [
    (["--seed", "-1"], "argument --seed: must be >= 0, got -1"),
    (["--num-objects", "0"], "argument --num-objects: must be >= 1, got 0"),
])
def test_bad_flags_name_the_flag(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exit_:
        main(["--out", str(tmp_path / "v"), *argv])
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_a_bad_noise_file_is_named_before_rendering(tmp_path, capsys):
    noise = tmp_path / "noise.yaml"
    noise.write_text("gp_sigma_m: .nan\n")
    assert main(["--out", str(tmp_path / "v"), "--noise", str(noise)]) == 2
    assert capsys.readouterr().err.startswith(f"mock-view: config error: {noise}")
    assert not (tmp_path / "v").exists()
