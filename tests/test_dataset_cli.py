import numpy as np
import pandas as pd
import pytest

from mtsafe_bench.cli import main
from mtsafe_bench.datasets import build


@pytest.fixture
def data_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "data"


def test_describe_prints_cards_and_writes_figures(data_dir, tmp_path, capsys):
    board = tmp_path / "board"
    code = main(["datasets", "describe", "--tasks", "EasySparse,HardDense", "--preset", "tiny",
                 "--workers", "2", "--out", str(board)])
    assert code == 0
    printed = capsys.readouterr().out
    assert all(word in printed for word in ("EasySparse", "HardDense", "arrival_rate", "collision_rate"))
    for name in ("dataset_scatter_tiny-s0.png", "dataset_radar_tiny-s0.png"):
        assert (board / "figures" / name).stat().st_size > 10_000
    table = pd.read_csv(board / "dataset_cards_tiny-s0.csv")
    assert list(table["task"]) == ["EasySparse", "HardDense"] and (table["trajectories"] == 4).all()


def test_minari_export_keeps_cost_in_infos(data_dir, capsys):
    minari = pytest.importorskip("minari")
    assert main(["datasets", "export", "--format", "minari", "--tasks", "EasyMean", "--preset", "tiny",
                 "--workers", "1"]) == 0
    assert "mtsafe_bench/EasyMean-tiny-s0-v0" in capsys.readouterr().out
    exported = minari.load_dataset("mtsafe_bench/EasyMean-tiny-s0-v0")
    ours = build(["EasyMean"], "tiny", workers=1)["EasyMean"]
    assert exported.total_steps == len(ours["rewards"])
    episode = next(exported.iterate_episodes())
    first = ours.trajectories()[0]
    assert np.allclose(episode.rewards, first.rewards)
    assert np.allclose(episode.infos["cost"][1:], first.costs)
    assert np.allclose(episode.observations[:-1], first.observations)
