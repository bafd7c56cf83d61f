"""The leaderboard page, opened in a real headless browser: its tables are the Markdown tables."""

import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

from conftest import SMALL_TASKS
from mtsafe_bench.cli import main

BROWSER = next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)


class Tables(HTMLParser):
    """Every table's rows of cell texts, as the browser's DOM holds them."""

    def __init__(self) -> None:
        super().__init__()
        self.tables, self.cell = [], None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self.cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.tables[-1][-1].append("".join(self.cell).strip())
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell.append(data)


def markdown_tables(text: str) -> list[list[list[str]]]:
    """The pipe tables of a Markdown file, cell texts without emphasis markers."""
    tables, rows = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            if not re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", line):
                rows.append([c.strip().replace("**", "").replace("`", "") for c in line.strip("|").split("|")])
        elif rows:
            tables.append(rows)
            rows = []
    return tables


def dom(page: Path, fragment: str = "") -> list[list[list[str]]]:
    out = subprocess.run([BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--dump-dom",
                          page.as_uri() + fragment], capture_output=True, text=True, timeout=120, check=True)
    parser = Tables()
    parser.feed(out.stdout)
    return parser.tables


@pytest.mark.skipif(BROWSER is None, reason="no headless browser: install Chromium (apt install chromium) to run it")
def test_the_page_shows_the_markdown_tables_and_sorts_them(agent_data, tmp_path):
    runs = tmp_path / "runs"
    for agent in ("random", "behavior"):
        assert main(["run", "--agent", agent, "--preset", "tiny", "--tasks", ",".join(SMALL_TASKS),
                     "--workers", "1", "--out", str(runs)]) == 0
    board = tmp_path / "board"
    assert main(["leaderboard", "--results", str(runs / "results"), "--out", str(board)]) == 0
    page = board / "index.html"
    text = page.read_text()
    assert "http://" not in text and "https://" not in text and 'src="data:image/png;base64,' in text
    expected = markdown_tables((board / "table_standard.md").read_text())
    shown = dom(page)
    assert shown == expected and len(shown) >= 2
    # sorted by the first agent's reward column, highest first, in the browser
    rows = dom(page, "#sort=0:1:desc")[0][1:]
    values = [float(re.match(r"-?\d+(\.\d+)?", row[1]).group(0)) for row in rows]
    assert values == sorted(values, reverse=True) and sorted(map(tuple, rows)) == sorted(map(tuple, shown[0][1:]))
