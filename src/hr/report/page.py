"""Tables and figures as the notebooks show them, and the one HTML report built from the executed notebooks.

In a notebook, :func:`table` writes a table as CSV under ``data/<profile>/tables/`` and shows it;
:func:`figure` writes a figure as PNG under ``figures/<profile>/`` and shows that PNG, so the report shows
exactly the file on disk whatever matplotlib backend is active. Both name the file they wrote (the profile
and seeds that made it are in the report's header).

:func:`build_html` merges executed notebooks into one self-contained page: code hidden, figures embedded
as data URIs, no external scripts, a table of contents, and the run's provenance at the top.
"""

from __future__ import annotations

import html
import io
import re
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from . import costs, glance
from .columns import AS_PRINTED, TEXT_SUFFIX, typed  # noqa: F401 (AS_PRINTED, TEXT_SUFFIX: read from here too)
from .context import Context
from .store import git_revision, package_versions, write_bytes_atomic, write_text_atomic


def _display(obj: Any) -> None:
    from IPython.display import display

    display(obj)


def _markdown(text: str) -> None:
    from IPython.display import Markdown

    _display(Markdown(text))


def table(ctx: Context, df: pd.DataFrame, name: str, caption: str = "", float_format: str = "{:.4g}",
          show: bool = True) -> None:
    """Write ``df`` to ``data/<profile>/tables/<name>.csv`` (:func:`typed`: one type per column) and show it
    with its caption, reasons in place (``show=False``: only say where it was written, for a table the notebook
    shows another way)."""
    path = ctx.tables_dir / f"{name}.csv"
    write_text_atomic(path, typed(df).to_csv(index=False))
    _markdown(f"**Table `{name}`** — {caption} _(`{path.relative_to(path.parents[3])}`)_")
    if show:
        view(df, float_format)


def view(df: pd.DataFrame, float_format: str = "{:.4g}") -> None:
    """Show a table without writing it (numbers with 4 significant digits, no index)."""
    def mixed(v):  # a column of numbers and reasons: its numbers formatted as the float columns are
        return float_format.format(v) if isinstance(v, float) else v

    styled = df.style.hide(axis="index").format(
        {c: float_format.format if pd.api.types.is_float_dtype(df[c]) else mixed for c in df.columns
         if pd.api.types.is_float_dtype(df[c]) or df[c].dtype == object})
    _display(styled)


def text(markdown: str) -> None:
    """Show a paragraph of markdown (computed text: a summary in words)."""
    _markdown(markdown)


def versus_paper(ctx: Context, name: str, measured: pd.DataFrame, caption: str = "") -> pd.DataFrame:
    """Save what this section measured for the reference entry ``name`` (``tables/measured/<name>.csv``,
    which the scorecard compares with ``data/paper_reference.yaml`` every time it is built) and show it
    beside the paper's numbers (the entry's comparison table). Returns the comparison."""
    from . import reference

    write_text_atomic(ctx.tables_dir / "measured" / f"{name}.csv", typed(measured).to_csv(index=False))
    compared = reference.compare(name, measured)
    table(ctx, compared, reference.entry(name)["table"], caption or f"paper vs this run, {name}")
    return compared


def figure(ctx: Context, fig, name: str, caption: str = "") -> None:
    """Save ``fig`` as ``figures/<profile>/<name>.png`` and show that file with its caption."""
    import matplotlib.pyplot as plt
    from IPython.display import Image

    path = ctx.figures_dir / f"{name}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())
    _display(Image(data=buf.getvalue(), format="png"))
    _markdown(f"**Figure `{name}`** — {caption} _(`{path.relative_to(path.parents[2])}`)_")


def note(text: str) -> None:
    """A remark beside a number (where this run differs from the paper, and why)."""
    _markdown(f"> **Note.** {text}")


# --- the HTML report ---------------------------------------------------------------------------------

_HEADING = re.compile(r'<h([12]) id="([^"]+)"[^>]*>(.*?)</h\1>', re.S)
_EXTERNAL_SCRIPT = re.compile(r'<script[^>]*src="https?://[^"]*"[^>]*>\s*</script>', re.S)
TOC_MARKER = "HR-TABLE-OF-CONTENTS"


def _seeds_row(ctx: Context) -> str:
    c = ctx.cfg
    return (f"final controllers: PPO {_seeds(c.ppo.final_seeds)}, SAC {_seeds(c.sac.final_seeds)}, GRPO "
            f"{_seeds(c.grpo.final_seeds)} (the kept seed per controller: section 1); sweeps and the untrained control: "
            f"seed {c.run.seed}; evaluation episode i reset with seed {c.evaluation.seed} + i (see `hr.report.seeds`)")


def _seeds(values) -> str:
    return ", ".join(str(v) for v in values)


def _numerics_row(ctx: Context) -> str:
    from .. import numerics

    d = numerics.describe()
    own = ", ".join(f"{c.upper()} trainings {getattr(ctx.cfg, c).numerics}" for c in ctx.cfg.run.controllers)
    return (f"**{d['mode']}**: MKL branch {d['mkl_cbwr']} (this CPU's automatic one: {d['mkl_auto_branch']}), "
            f"ATen kernels {d['aten_cpu_capability']}, each trial limited to one torch thread; per controller: {own}; "
            f"every artifact's manifest records the setting it was built under (`hr.numerics`; README, "
            f"\"The same numbers on every CPU\")")


def _header_markdown(ctx: Context, overrides: dict[str, Any], started: str, answers: pd.DataFrame | None = None) -> str:
    versions = package_versions()
    rows = "\n".join(f"| {k} | {v} |" for k, v in versions.items())
    changed = ", ".join(f"`{k} = {v}`" for k, v in overrides.items()) or "none"
    return f"""# Evaluating Hybrid Rollout for Efficient Robotic Simulation — reproduction report

| | |
|---|---|
| profile | **{ctx.profile}** |
| parameter overrides | {changed} |
| seeds | {_seeds_row(ctx)} |
| numerical setting | {_numerics_row(ctx)} |
| git revision | `{git_revision()}` |
| generated | {started} |

{gate_banner(ctx.tables_dir)}
## At a glance

Every question this report asks, its answer in this run, the number it rests on and the sample: table
`at_a_glance`, built from the sections' tables (a link opens the section that decides it).

{glance.markdown(answers) if answers is not None and len(answers) else "No section's tables are here yet."}

Every table and figure below was produced by this run from the artifacts under `data/{ctx.profile}/`
(tables as CSV in `data/{ctx.profile}/tables/`, figures as PNG in `figures/{ctx.profile}/`).
Where this project differs from the paper, a note says so beside the number.

<details><summary>Package versions</summary>

| package | version |
|---|---|
{rows}

</details>

<details><summary>Every parameter of this profile</summary>

<pre>{html.escape(ctx.cfg.describe())}</pre>

</details>

{costs.appendix_markdown(ctx.tables_dir, ctx.figures_dir)}

## Contents

{TOC_MARKER}
"""


def build_html(ctx: Context, notebooks: Sequence[Path], out: Path, overrides: dict[str, Any], started: str) -> Path:
    """Merge executed notebooks into one self-contained HTML page at ``out``."""
    import nbformat
    from nbconvert import HTMLExporter
    from traitlets.config import Config

    answers = glance.build(ctx.tables_dir)
    write_text_atomic(ctx.tables_dir / "at_a_glance.csv", answers.to_csv(index=False))
    merged = nbformat.v4.new_notebook()
    merged.cells.append(nbformat.v4.new_markdown_cell(_header_markdown(ctx, overrides, started, answers)))
    front = [p for p in notebooks if p.stem.endswith("scorecard")]  # runs last, reads first
    for path in front + [p for p in notebooks if p not in front]:
        nb = nbformat.read(str(path), as_version=4)
        section = path.stem[:2]
        merged.cells.append(nbformat.v4.new_markdown_cell(f'<a id="{glance.anchor(section)}"></a>'))
        first = True
        for cell in nb.cells:
            cell["id"] = f"{section}-{cell.get('id', len(merged.cells))}"  # unique across notebooks
            tags = set(cell.get("metadata", {}).get("tags", []))
            if tags & {"parameters", "injected-parameters", "remove"}:
                continue
            if cell.cell_type == "code":  # library warnings stay in the executed notebook, not the report
                cell.outputs = [_folded_output(o) for o in cell.get("outputs", []) if o.get("name") != "stderr"]
            elif cell.cell_type == "markdown":
                cell.source = _folded_markdown(cell.source, glance.opening(answers, section) if first else None)
                first = False
            merged.cells.append(cell)
    merged.metadata = nbformat.read(str(notebooks[0]), as_version=4).metadata if notebooks else {}
    c = Config()
    c.HTMLExporter.exclude_input = True
    c.HTMLExporter.exclude_input_prompt = True
    c.HTMLExporter.exclude_output_prompt = True
    exporter = HTMLExporter(config=c, template_name="lab")
    body, _ = exporter.from_notebook_node(merged)
    body = _EXTERNAL_SCRIPT.sub("", body)  # self-contained: nothing is fetched when the page opens
    body = body.replace(f"<p>{TOC_MARKER}</p>", _toc(body), 1)
    title = f"hr report ({ctx.profile})"
    body = re.sub(r"<title>.*?</title>", f"<title>{html.escape(title)}</title>", body, count=1, flags=re.S)
    write_text_atomic(out, body)
    return out


FOLD_ROWS = 6  # a table of more rows is shown folded (its caption and row count stay visible)
_NOTE = "> **Note.** "


def _folded_markdown(source: str, opening: str | None) -> str:
    """A notebook's markdown cell as the report shows it: its heading, then (for a section's first cell) the
    section's answer in one paragraph (:func:`hr.report.glance.opening`), then the prose folded into a
    ``<details>`` block titled "How this is measured" (only a heading or a short line stays as it is)."""
    lines = source.strip().splitlines()
    head = [ln for ln in lines[:1] if ln.startswith("#")]
    body = "\n".join(lines[len(head):]).strip()
    parts = head + ([f"**This run's answer.** {opening}"] if opening else [])
    if body and (len(body.split()) > 40 or opening):
        parts.append(f"<details><summary>How this is measured</summary>\n\n{body}\n\n</details>")
    elif body:
        parts.append(body)
    return "\n\n".join(parts)


def _fold_text(text: str) -> str:
    """A note or a paragraph of computed text: its first sentence shown, the rest folded (40 words or fewer:
    shown whole)."""
    if text.startswith("#"):  # a heading stays whole; the text under it is folded as a paragraph
        head, _, rest = text.partition("\n")
        return head + ("\n\n" + _fold_text(rest.strip()) if rest.strip() else "")
    prefix = _NOTE if text.startswith(_NOTE) else ""
    inner = text[len(prefix):]
    m = re.search(r"(?<=[.!?:])\s+(?=[A-Z*(`])", inner)
    if not m or len(inner.split()) <= 40:
        return text
    first, rest = inner[:m.start()], inner[m.end():]
    return f"{prefix}{first}\n\n<details><summary>more</summary>\n\n{rest}\n\n</details>"


def _folded_output(out: dict) -> dict:
    """A cell output as the report shows it: a long note's detail and a long table folded (:data:`FOLD_ROWS`)."""
    data = out.get("data") or {}
    md, htm = data.get("text/markdown"), data.get("text/html")
    if isinstance(md, str) and not md.startswith(("**Table `", "**Figure `")):
        data["text/markdown"] = _fold_text(md)
    elif isinstance(htm, str) and "<table" in htm:
        rows = max(htm.count("<tr") - 1, 0)
        if rows > FOLD_ROWS:
            data["text/html"] = f"<details><summary>Show the table ({rows} rows)</summary>\n{htm}\n</details>"
    return out


def visible_words(body: str) -> int:
    """Words a reader sees on the page with every ``<details>`` block closed (its summary line counts):
    scripts, styles and tags left out."""
    text = re.sub(r"<(script|style)\b.*?</\1>", " ", body, flags=re.S | re.I)
    while True:  # innermost first: a details block holding another
        folded = re.sub(r"<details\b[^>]*>\s*<summary\b[^>]*>(.*?)</summary>(?:(?!<details\b).)*?</details>",
                        r" \1 ", text, flags=re.S | re.I)
        if folded == text:
            break
        text = folded
    text = html.unescape(re.sub(r"<[^>]+>", " ", text))
    return len(re.findall(r"\w[\w.,%/×x-]*", text))


def _toc(body: str) -> str:
    items = []
    for level, anchor, text in _HEADING.findall(body):
        label = re.sub(r"<[^>]+>", "", text).replace("¶", "").strip()
        if not label or label == "Contents" or label.startswith("Evaluating Hybrid Rollout"):
            continue
        indent = "" if level == "1" else "margin-left:1.5em;"
        items.append(f'<li style="{indent}"><a href="#{anchor}">{html.escape(label)}</a></li>')
    return '<ul class="hr-toc">' + "\n".join(items) + "</ul>"


def left_out(controllers) -> None:
    """Say, at the top of a section, which controllers it leaves out and why (the gate of section 1)."""
    for c, why in controllers.failed.items():
        note(f"**{c.upper()} is left out of this section.** {why}. Every table and figure below is built on "
             f"the controllers that passed.")


def gate_banner(tables_dir: Path) -> str:
    """The report's opening banner when a controller failed the gate ('' when every controller passed)."""
    gate = tables_dir / "controller_gate.csv"
    if not gate.exists():
        return ""
    failed = [r for r in pd.read_csv(gate).itertuples() if not bool(r.passed)]
    if not failed:
        return ""
    items = "\n".join(f"- {r.reason}." for r in failed)
    names = ", ".join(r.controller.upper() for r in failed)
    return (f"> **Controller gate failed: {names}.** Section 1 reports it; sections 2 to 6 leave it out (each says "
            f"so at its top), and the scorecard marks its rows \"not comparable\" with the reason.\n>\n"
            + "\n".join(f"> {line}" for line in items.splitlines()) + "\n\n")
