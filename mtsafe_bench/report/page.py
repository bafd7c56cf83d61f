"""The leaderboard as one static, self-contained HTML page (`leaderboard/index.html`).

It renders the same Markdown that the build writes from the raw records (the front page and every
experiment's tables, with their intervals), so the page and the Markdown never disagree, and
embeds every figure as a data URI: it opens from a file, offline, with no server and no external
asset. A click on a column header sorts the table's rows by that column (numbers by their value,
the leading number of "12.3 [10.1, 14.5]"); `#sort=<table>:<column>` in the address sorts on load.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from mtsafe_bench.common.files import atomic_write_text

STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 1400px; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 12px; }
th, td { border: 1px solid #ccc; padding: 3px 6px; text-align: left; vertical-align: top; }
th { background: #f2f2f2; cursor: pointer; user-select: none; }
th.sorted-up::after { content: " \\25B2"; } th.sorted-down::after { content: " \\25BC"; }
img { max-width: 100%; } code { background: #f5f5f5; padding: 0 2px; }
section { border-top: 2px solid #ddd; margin-top: 2em; }
"""

SCRIPT = """
function leadingNumber(text) {
  const m = text.replace(/\\*/g, '').trim().match(/^[-+]?\\d+(\\.\\d+)?(e[-+]?\\d+)?/i);
  return m ? parseFloat(m[0]) : null;
}
function sortTable(table, column, descending) {
  const body = table.tBodies[0];
  const rows = Array.from(body.rows);
  rows.sort((a, b) => {
    const x = a.cells[column].textContent, y = b.cells[column].textContent;
    const nx = leadingNumber(x), ny = leadingNumber(y);
    const order = (nx !== null && ny !== null) ? nx - ny : x.localeCompare(y);
    return descending ? -order : order;
  });
  rows.forEach(row => body.appendChild(row));
  Array.from(table.tHead.rows[0].cells).forEach((th, i) => {
    th.classList.toggle('sorted-up', i === column && !descending);
    th.classList.toggle('sorted-down', i === column && descending);
  });
}
document.querySelectorAll('table').forEach((table, t) => {
  table.id = 'table' + t;
  Array.from(table.tHead.rows[0].cells).forEach((th, column) => {
    th.addEventListener('click', () => sortTable(table, column, th.classList.contains('sorted-up')));
  });
});
const wanted = location.hash.match(/^#sort=(\\d+):(\\d+)(:desc)?$/);
if (wanted) sortTable(document.getElementById('table' + wanted[1]), Number(wanted[2]), Boolean(wanted[3]));
"""


def _render(markdown: str, folder: Path) -> str:
    """Markdown (tables included) as HTML, every local PNG it shows embedded."""
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark").enable("table").render(markdown)

    def embed(match: re.Match) -> str:
        path = folder / html.unescape(match.group(1))
        if path.suffix != ".png" or not path.is_file():
            return match.group(0)
        return f'src="data:image/png;base64,{base64.b64encode(path.read_bytes()).decode()}"'

    return re.sub(r'src="([^"]+)"', embed, body)


def _figures(folder: Path) -> str:
    """The figures of one table folder, embedded."""
    images = sorted((folder / "figures").glob("*.png"))
    return "".join(f'<figure><img alt="{html.escape(p.stem)}" src="data:image/png;base64,'
                   f'{base64.b64encode(p.read_bytes()).decode()}"><figcaption>{html.escape(p.stem)}</figcaption>'
                   "</figure>" for p in images)


def build_page(folder: Path, title: str = "mtsafe-bench leaderboard") -> Path:
    """`<folder>/index.html`: the folder's README.md (the front page), then each folder of tables
    (`table_*.md`, the folder itself or one level down) with its figures."""
    folder = Path(folder)
    parts = []
    readme = folder / "README.md"
    if readme.exists():
        parts.append(_render(readme.read_text(), folder))
    table_folders = sorted({p.parent for p in [*folder.glob("table_*.md"), *folder.glob("*/table_*.md")]})
    for tables in table_folders:
        name = "tables" if tables == folder else tables.name
        blocks = "".join(_render(p.read_text(), tables) for p in sorted(tables.glob("table_*.md")))
        parts.append(f'<section id="{html.escape(name)}"><h2>{html.escape(name)}</h2>{blocks}{_figures(tables)}'
                     "</section>")
    page = (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            f"<style>{STYLE}</style></head><body>{''.join(parts)}<script>{SCRIPT}</script></body></html>\n")
    return atomic_write_text(folder / "index.html", page)
