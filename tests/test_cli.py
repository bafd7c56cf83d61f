import pandas as pd
import pytest

from mtsafe_bench.cli import main


def test_tasks_lists_all_nine_with_splits(capsys):
    assert main(["tasks", "--descriptions"]) == 0
    out = capsys.readouterr().out
    for name in ("EasySparse", "MediumMean", "HardDense", "unseen", "mtsafe_bench/HardDense-v0"):
        assert name in out
    assert "roundabout" in out


def test_unknown_task_is_a_clear_error(capsys):
    assert main(["drive", "--tasks", "EasySparse,Nowhere"]) == 2
    err = capsys.readouterr().err
    assert "Nowhere" in err and "EasySparse" in err and "HardDense" in err


def test_drive_prints_and_writes_results(tmp_path, capsys):
    code = main(["drive", "--tasks", "EasySparse", "--driver", "cautious", "--episodes", "1",
                 "--workers", "1", "--out", str(tmp_path)])
    assert code == 0
    assert "EasySparse" in capsys.readouterr().out
    frame = pd.read_csv(tmp_path / "scripted_drivers.csv")
    assert list(frame["task"]) == ["EasySparse"]
    assert {"reward", "cost", "arrived", "cost_proximity", "length"} <= set(frame.columns)
    assert frame["length"].iloc[0] > 10


def test_bad_arguments_exit_with_usage():
    with pytest.raises(SystemExit):
        main(["drive", "--driver", "reckless"])
