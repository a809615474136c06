"""The report of a recipe run: ``report.md`` and a small self-contained ``report.html``.

The verdict comes first (every step passed, or the step it stopped at and why, or that the run is
still going or was interrupted), then the thesis-versus-ecobench table, the steps, the input files
with their SHA-256 and the figures. Paths are shown relative to the output folder, the bundled
data as ``{datasets}/...`` and the recipe's folder as ``{recipe_dir}/...``; nothing names a folder
of the machine. The HTML is the Markdown rendered by markdown-it-py (tables with header cells,
code, emphasis), with a short stylesheet and the figures inlined as PNG data.
"""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path
from typing import Any

from ecobench.data.cycles import dataset_path
from ecobench.data.files import atomic_write_text, file_sha256

#: suffixes of input files hashed into the report
INPUT_SUFFIXES = (".csv", ".png", ".jpg", ".jpeg", ".mat", ".tir", ".toml")

STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 72rem; margin: 2rem auto;
       padding: 0 1rem; color: #1d232a; line-height: 1.45; }
h1 { font-size: 1.6rem; margin-bottom: .2rem; } h2 { font-size: 1.2rem; margin-top: 2rem; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: .6rem 0; font-size: .9rem; }
th, td { border: 1px solid #ccd; padding: .25rem .5rem; vertical-align: top; text-align: left; }
th { background: #eef1f5; } tr:nth-child(even) td { background: #fafbfc; }
code { font-family: ui-monospace, Menlo, Consolas, monospace; font-size: .85em; background: #f2f4f7; padding: 0 .2em; }
.verdict { padding: .6rem .9rem; border-radius: .3rem; font-weight: 600; }
.pass { background: #e6f4ea; color: #185a2b; } .fail { background: #fdecea; color: #8a1c12; }
img { max-width: 100%; border: 1px solid #eee; } figure { margin: 1rem 0; } figcaption { font-size: .85rem; color: #556; }
"""


def shown_path(path: str | os.PathLike, out_dir: Path, recipe_dir: Path | None = None) -> str:
    """A path as the report shows it: relative to the output folder, ``{datasets}/...``,
    ``{recipe_dir}/...``, else the bare file name (never a folder of the machine)."""
    p = Path(os.path.realpath(path))
    roots = [(Path(os.path.realpath(out_dir)), ""), (Path(os.path.realpath(dataset_path(""))), "{datasets}/")]
    if recipe_dir is not None:
        roots.append((Path(os.path.realpath(recipe_dir)), "{recipe_dir}/"))
    for root, prefix in roots:
        if p == root or root in p.parents:
            return prefix + (str(p.relative_to(root)) if p != root else ".")
    return p.name


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return "—" if value is None else str(value)


def _cell(text: Any) -> str:
    """Table-cell text: pipes escaped, no line breaks."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _value(value: Any, run) -> str:
    """An input value as the recipe wrote it; an absolute path shown as :func:`shown_path` does."""
    if isinstance(value, list):
        return "[" + ", ".join(_value(v, run) for v in value) + "]"
    if isinstance(value, str) and os.path.isabs(value):
        return shown_path(value, run.out_dir, run.path.resolve().parent)
    return _fmt(value)


def _verdict(run, running: bool) -> tuple[bool, str]:
    if running:
        return False, "Running: this run has not finished (if nothing is running, it was stopped before its end)."
    if run.interrupted:
        done = ", ".join(s.name for s in run.steps) or "none"
        return False, f"Interrupted: the run was stopped before its end (steps finished: {done})."
    if run.failed_step:
        failed = run.steps[-1]
        return False, f"Failed: stopped at step `{failed.name}` (exit {failed.exit_code}): {failed.error}"
    return True, f"Passed: all {len(run.steps)} steps passed their checks."


def report_markdown(run, *, running: bool = False) -> tuple[str, list[Path]]:
    """The Markdown of the report and the figures it shows."""
    from ecobench import __version__

    r = run.recipe.recipe
    ok, verdict = _verdict(run, running)
    recipe_dir = run.path.resolve().parent
    lines = [f"# {r.name}", "", f"**{verdict}**", "", r.description, "",
             f"ecobench {__version__}; recipe `{run.path.name}` (sha256 `{file_sha256(run.path)[:16]}`); "
             f"parameter set `{run.params_path.name}`.", ""]
    rows = run.compare_rows()
    if rows:
        lines += ["## Thesis versus ecobench", "", "| quantity | thesis | ecobench | difference | why |",
                  "|---|---|---|---|---|"]
        for row in rows:
            diff = "—" if row["difference_pct"] is None else f"{row['difference_pct']:+.1f} %"
            unit = f" ({row['unit']})" if row["unit"] else ""
            lines.append(f"| {_cell(row['label'] + unit)} | {_cell(_fmt(row['thesis']))} | {_cell(_fmt(row['ecobench']))} "
                         f"| {diff} | {_cell(row['note'])} |")
        lines.append("")
    lines += ["## Steps", "", "| step | command | inputs | exit | time (s) |", "|---|---|---|---|---|"]
    for s in run.steps:
        given = ", ".join(f"{k} = {_value(v, run)}" for k, v in s.inputs.items())
        lines.append(f"| {_cell(s.name)} | `{s.command}` | {_cell(given) or '—'} | {s.exit_code} | {s.seconds:.2f} |")
    if run.failed_step:
        failed = run.steps[-1]
        lines += ["", f"**Stopped at step `{failed.name}` (exit {failed.exit_code}):** {_cell(failed.error)}"]
    inputs = _input_hashes(run, recipe_dir)
    if inputs:
        lines += ["", "## Inputs", "", "| file | sha256 |", "|---|---|"]
        lines += [f"| `{name}` | `{digest}` |" for name, digest in inputs]
    pictures = _pictures(run)
    if pictures:
        lines += ["", "## Figures", ""] + [f"![{p.stem}]({shown_path(p, run.out_dir)})" for p in pictures]
    return "\n".join(lines) + "\n", pictures


def write_report(run, *, running: bool = False) -> Path:
    """Write ``report.md`` and ``report.html`` (figures inline) into the output folder, atomically."""
    text, pictures = report_markdown(run, running=running)
    atomic_write_text(run.out_dir / "report.html", report_html(text, pictures, run.out_dir))
    atomic_write_text(run.out_dir / "report.md", text)
    return run.out_dir / "report.md"


def report_html(markdown: str, pictures: list[Path], out_dir: Path) -> str:
    """The Markdown rendered as one self-contained page (figures as data URLs)."""
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    body = md.render(markdown)
    for p in pictures:
        rel = html.escape(shown_path(p, out_dir))
        data = base64.b64encode(p.read_bytes()).decode()
        body = body.replace(f'src="{rel}"', f'src="data:image/png;base64,{data}"')
    verdict_class = "pass" if "<strong>Passed:" in body else "fail"
    body = body.replace("<p><strong>", f'<p class="verdict {verdict_class}"><strong>', 1)
    title = html.escape(markdown.splitlines()[0].lstrip("# ").strip() if markdown else "ecobench report")
    return (f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title} — ecobench report</title>"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><style>{STYLE}</style></head>\n"
            f"<body>\n{body}</body></html>\n")


def _files(run) -> list[tuple[str, Path]]:
    """(input name, path) of every file named in the steps' inputs (after placeholders)."""
    found = []
    for s in run.steps:
        for name, value in s.inputs.items():
            for item in (value if isinstance(value, list) else [value]):
                if isinstance(item, str):
                    found.append((name, Path(run.expand(item))))
    return found


def _input_hashes(run, recipe_dir: Path) -> list[tuple[str, str]]:
    seen: dict[str, str] = {}
    for _, p in _files(run):
        if p.suffix.lower() in INPUT_SUFFIXES and p.is_file() and not _under(p, run.out_dir):
            seen.setdefault(shown_path(p, run.out_dir, recipe_dir), file_sha256(p))
    return list(seen.items())


def _pictures(run) -> list[Path]:
    found: list[Path] = []
    for _, p in _files(run):
        if p.suffix.lower() == ".png" and _under(p, run.out_dir) and p.is_file() and p not in found:
            found.append(p)
    return found


def _under(path: Path, folder: Path) -> bool:
    real, root = Path(os.path.realpath(path)), Path(os.path.realpath(folder))
    return root in real.parents
