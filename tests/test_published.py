"""The published front page (`leaderboard/README.md`) is what today's code makes of its committed raw
records. A change to the statistics, the claims, the competence section or the way records are
matched to their configuration that would alter a published number fails here until the page is
rebuilt (`mtsafe-bench reproduce --preset cpu --out leaderboard/raw --leaderboard leaderboard
--tables-only`), so the page never states what the code would not."""

from pathlib import Path

from mtsafe_bench.eval.results import read_results
from mtsafe_bench.repro.front_page import reproduction_readme
from mtsafe_bench.repro.jobs import RAW_FOLDER

LEADERBOARD = Path(__file__).resolve().parents[1] / "leaderboard"
# lines that name the moment and the machine of the build, not its results
VOLATILE = ("- generated:", "- machine:")


def stable_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if not line.startswith(VOLATILE)]


def test_the_published_front_page_is_what_its_raw_records_give():
    root, readme = LEADERBOARD / RAW_FOLDER, LEADERBOARD / "README.md"
    files = [p.relative_to(LEADERBOARD) for p in LEADERBOARD.rglob("*")
             if p.is_file() and p != readme and p.relative_to(LEADERBOARD).parts[0] != RAW_FOLDER]
    rebuilt = reproduction_readme(root, "cpu", read_results(root / "results"), files)
    assert "## The paper's claims and ours" in rebuilt
    assert stable_lines(rebuilt) == stable_lines(readme.read_text())
