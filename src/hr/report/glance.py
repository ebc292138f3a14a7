"""The report's first page, "At a glance": one row for every question the report asks, built from the tables
the sections wrote (never typed in), each with its answer, the number and its interval or margin, the sample
it rests on and the section that decides it.

:func:`build` reads ``data/<profile>/tables/`` and returns the table (every column text: the answer and a
number formatted as its section states it); a question whose table this run did not write is left out, and
:func:`markdown` renders it with links to the sections (``#sec-NN`` anchors, :func:`anchor`). The same rows,
by section, open each section of the report (:func:`opening`)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pandas as pd

COLUMNS = ["section", "question", "answer", "number", "sample", "table"]
SECTIONS = {"01": "1. Controllers", "02": "2. World models", "03": "3. Hybrid rollout", "04": "4. The fast engine",
            "05": "5. Fidelity", "06": "6. The framework", "07": "7. Scorecard", "08": "8. Hybrid training",
            "09": "9. Contact", "10": "10. Simulators"}
# the scorecard's entries, each asked as one question of its section (the per-number verdicts are the scorecard's)
ENTRIES = {"world_model_datasets": ("02", "the dataset sizes"), "datasets": ("02", "the dataset sizes"),
           "world_model_one_step": ("02", "the world model's one-step accuracy (R², MSE)"),
           "drift": ("02", "the world model's drift"), "imagination": ("02", "imagination-only control"),
           "step_cost": ("03", "the per-step costs"), "hybrid_runtime": ("03", "the runtime against N (Figure 12)"),
           "table5": ("03", "Table 5 (success at N = 10, 100)"), "hybrid_reward": ("03", "the hybrid reward"),
           "frame_skip": ("03", "the frame-skip baseline"), "table2": ("03", "Table 2"),
           "statistics": ("03", "the statistical tests' conclusions")}
MARGIN = 0.05


def _read(tables: Path, name: str) -> pd.DataFrame | None:
    path = tables / f"{name}.csv"
    return pd.read_csv(path) if path.exists() else None


def _f(x: float, digits: int = 3) -> str:
    return f"{float(x):.{digits}f}"


def _or_reason(row, col: str, digits: int) -> str:
    """A typed table's number, or its reason where it has none (its ``<col>_text``)."""
    v = pd.to_numeric(pd.Series([row[col]]), errors="coerce").iloc[0]
    if pd.notna(v):
        return _f(v, digits)
    return str(row.get(f"{col}_text", row[col]))


def _interval(low: float, high: float) -> str:
    return f"[{_f(low)}, {_f(high)}]"


def anchor(section: str) -> str:
    """The HTML anchor of a section's first cell (``page.build_html`` places it), from its number ("05") or
    its title ("5. Fidelity")."""
    number = section.split(".")[0] if "." in section else section
    return f"sec-{int(number):02d}"


def _controllers(tables: Path) -> list[dict]:
    summary, card, ev = (_read(tables, n) for n in ("controller_seed_summary", "scorecard", "controller_evaluation"))
    if summary is None:
        return []
    rows = []
    for r in summary.itertuples():
        q = f"controller_evaluation: {r.controller} {r.mode} success_rate"
        verdict = card.loc[card.quantity == q, "verdict"] if card is not None else pd.Series(dtype=str)
        eps = ev[(ev.controller == r.controller) & (ev["mode"] == r.mode) & (ev.seed == r.selected_seed)] if ev is not None else ev
        n = int(eps.episodes.iloc[0]) if eps is not None and len(eps) else 0
        rows.append({"section": "01", "question": f"Does {r.controller.upper()} ({r.mode}) reach the paper's success "
                     f"rate ({_f(r.paper_success, 2)})?",
                     "answer": str(verdict.iloc[0]) if len(verdict) else "not on the scorecard",
                     "number": f"{_f(r.selected_success)} (the kept seed); mean over seeds {_f(r.success_mean)} "
                               f"{_interval(r.mean_ci_low, r.mean_ci_high)}",
                     "sample": f"{n} episodes, {int(r.seeds)} seeds ({int(r.seeds_at_paper_success)} at the paper's rate)",
                     "table": "controller_seed_summary"})
    return rows


def _scorecard(tables: Path) -> list[dict]:
    card, counts = _read(tables, "scorecard"), _read(tables, "scorecard_counts")
    rows = []
    if counts is not None:
        c = dict(zip(counts.verdict, counts["count"]))
        total = int(sum(c.values()))
        comparable = c.get("reproduced", 0) + c.get("not reproduced", 0)
        rows.append({"section": "07", "question": "How many of the paper's numbers does this run reproduce?",
                     "answer": f"{c.get('reproduced', 0)} reproduced, {c.get('not reproduced', 0)} not",
                     "number": f"{c.get('reproduced', 0)} of {comparable} comparable"
                               + (f" ({c.get('reproduced', 0) / comparable:.0%})" if comparable else ""),
                     "sample": f"{total} numbers ({c.get('not comparable', 0)} not comparable)", "table": "scorecard_counts"})
    if card is None:
        return rows
    for entry, (section, what) in ENTRIES.items():
        g = card[card.entry == entry]
        if g.empty:
            continue
        ok, bad = int((g.verdict == "reproduced").sum()), int((g.verdict == "not reproduced").sum())
        answer = ("not comparable" if ok + bad == 0 else "reproduced" if bad == 0 else
                  "not reproduced" if ok == 0 else "partly reproduced")
        rows.append({"section": section, "question": f"Does this run reproduce the paper's numbers for {what}?",
                     "answer": answer, "number": f"{ok} of {ok + bad} comparable numbers reproduced",
                     "sample": f"{len(g)} numbers ({len(g) - ok - bad} not comparable)", "table": "scorecard"})
    return rows


def _engine(tables: Path) -> list[dict]:
    targets = _read(tables, "engine_targets")
    if targets is None:
        return []
    rows = []
    for path, g in targets[targets.path != "paper"].groupby("path", sort=False):
        met = g.speedup_met.astype(str)
        if met.str.startswith("not assessed").any():
            answer = "not assessed: " + met[met.str.startswith("not assessed")].iloc[0].split(": ", 1)[1]
        else:
            answer = "met" if (met == "met").all() else f"not met for {', '.join(g.controller[met != 'met'])}"
        speeds = pd.to_numeric(g.speedup, errors="coerce")
        number = (", ".join(f"{c} {s:.1f}x" for c, s in zip(g.controller, speeds)) if speeds.notna().all()
                  else "not measured")
        rows.append({"section": "04", "question": f"Does the {path} engine reach {_f(g.speedup_target.iloc[0], 0)}x "
                     f"at N = {int(g.sync_interval.iloc[0])} (T = {int(g.horizon.iloc[0])})?", "answer": answer,
                     "number": number, "sample": f"{len(g)} controllers, batch {int(g.batch.iloc[0])}",
                     "table": "engine_targets"})
    return rows


def _fidelity(tables: Path) -> list[dict]:
    goal = _read(tables, "fidelity_goal")
    if goal is None:
        return []
    return [{"section": "05", "question": f"Is {r.controller.upper()}'s hybrid final-state success within {MARGIN} of the "
             "simulator's at 3.34x or more?", "answer": str(r.goal).split(" (")[0],
             "number": f"error {_f(r.final_state_error)} {_interval(r.error_95_low, r.error_95_high)} at "
                       f"{float(r.speedup):.1f}x ({r.configuration})",
             "sample": f"{int(r.episodes)} episodes", "table": "fidelity_goal"} for r in goal.itertuples()]


def _training(tables: Path) -> list[dict]:
    gains = _read(tables, "hybrid_training_gains")
    if gains is None:
        return []
    rows = []
    for r in gains[gains.sync_interval > 1].itertuples():
        ratio = pd.to_numeric(pd.Series([r.cpu_s_vs_n1]), errors="coerce").iloc[0]
        answer = ("not decided: a seed never reached 0.95" if pd.isna(ratio) else
                  "yes" if ratio < 1 else "no")
        rows.append({"section": "08", "question": f"Does {r.algo.upper()} trained at N = {int(r.sync_interval)} ({r.model} "
                     "model) reach 0.95 in less CPU time than at N = 1?", "answer": answer,
                     "number": "no ratio" if pd.isna(ratio) else f"{ratio:.2f}x the CPU seconds of N = 1",
                     "sample": f"{int(r.seeds_reaching_095)} of {int(r.seeds)} seeds reached 0.95",
                     "table": "hybrid_training_gains"})
    return rows


def _contact(tables: Path) -> list[dict]:
    rows = []
    dec = _read(tables, "contact_decision")
    if dec is not None and len(dec):
        d = dec.iloc[0]
        yes = d.estimate_verdict == "within" and float(d.speedup) >= 3.0
        rows.append({"section": "09", "question": f"Is there a PandaPush configuration whose estimate lies within {MARGIN} of "
                     "the simulator's at 3x or more (chosen on one set of episodes, decided on fresh ones)?",
                     "answer": "yes" if yes else "no",
                     "number": f"error {_f(d.final_state_error)} {_interval(d.final_state_error_low, d.final_state_error_high)}"
                               f" at {float(d.speedup):.1f}x ({d.model}, {d.sync_mode}, {d.schedule}, N = {int(d.sync_interval)})",
                     "sample": f"{int(d.episodes)} episodes", "table": "contact_decision"})
    claim, choice = _read(tables, "contact_controller_claim"), _read(tables, "contact_controller_choice")
    if claim is not None and len(claim):
        c = claim.iloc[0]
        eps = int(choice.episodes.min()) if choice is not None and len(choice) else 0
        rows.append({"section": "09", "question": "Does the hybrid estimate rank the push controllers as the simulator does?",
                     "answer": str(c.claim).split(":")[0],
                     "number": f"Spearman {_or_reason(c, 'spearman_rho', 2)}; largest error "
                               f"{_or_reason(c, 'largest_error', 3)} ({c.largest_error_controller})",
                     "sample": f"{int(c.controllers)} controllers, {eps} episodes each", "table": "contact_controller_claim"})
    surface = _read(tables, "contact_surface")
    if surface is not None and len(surface) and (surface.rules == "scene").any():
        ruled = surface[surface.rules == "scene"]
        off = int(ruled.imagined_cubes_off_surface.sum())
        rows.append({"section": "09", "question": "Under the scene's rules, does every imagined cube stay on the table's "
                     "surface?", "answer": "yes" if off == 0 else "no",
                     "number": f"{off} cubes off the surface (without the rules: "
                               f"{int(surface[surface.rules == 'none'].imagined_cubes_off_surface.sum())})",
                     "sample": f"{int(ruled.episodes.iloc[0])} episodes x {len(ruled)} families", "table": "contact_surface"})
    return rows


def _simulators(tables: Path) -> list[dict]:
    rows = []
    pays = _read(tables, "simulators_pays_up_to")
    if pays is None:
        return rows
    for p in pays.itertuples():
        yes = pd.notna(p.synced_speedup_within)
        number = (f"{float(p.synced_speedup_within):.1f}x at N = {int(p.synced_sync_interval)}, {p.synced_sync_mode} "
                  f"(error up to {_f(p.synced_error_high)})" if yes else p.synced_speedup_within_text)
        if pd.notna(p.imagined_speedup_within):
            number += f"; imagination alone (N >= T) {float(p.imagined_speedup_within):.1f}x"
        who = "" if getattr(p, "controller", "scripted") == "scripted" else " with a trained SAC + HER controller"
        rows.append({"section": "10", "question": f"On {p.task} ({p.simulator}){who}, does hybrid rollout pay with its estimate "
                     f"within {MARGIN} of the simulator's?", "answer": "yes" if yes else "no", "number": number,
                     "sample": f"{int(p.episodes)} episodes", "table": "simulators_pays_up_to"})
    even = _read(tables, "simulators_break_even")
    for r in (even.itertuples() if even is not None and "break_even_step_ms" in even else ()):
        if pd.isna(r.break_even_step_ms):
            continue
        rows.append({"section": "10", "question": f"Above what simulator step cost does {r.algo.upper()} trained at N = "
                     f"{r.sync_interval} ({r.model} model) take fewer CPU seconds to 0.95 than at N = 1?",
                     "answer": f"{float(r.break_even_step_ms):.2f} ms a step",
                     "number": f"{float(r.break_even_over_measured):.2f}x the {float(r.step_ms_measured):.2f} ms measured "
                               f"({'saves' if str(r.saves_cpu_now).lower() == 'true' else 'does not save'} CPU time now)",
                     "sample": "section 8's runs (medians over seeds)", "table": "simulators_break_even"})
    return rows


def _regenerated(tables: Path) -> list[dict]:
    """Per report section, whether this run regenerated each of the paper's tables and figures it owns."""
    items = _read(tables, "paper_items")
    if items is None:
        return []
    rows = []
    for title, g in items.groupby("report_section", sort=False):
        number = title.split(".")[0]
        if not number.isdigit():
            continue
        done = g.written_by_this_run.astype(str).str.lower() == "true"
        missing = ", ".join(g.paper[~done])
        rows.append({"section": f"{int(number):02d}", "question": f"Does this run regenerate the paper's "
                     f"{', '.join(g.paper)}?", "answer": "yes" if done.all() else "partly",
                     "number": f"{int(done.sum())} of {len(g)}" + (f" (not written by this run: {missing})" if missing else ""),
                     "sample": "every table and figure of the section", "table": "paper_items"})
    return rows


BUILDERS: tuple[Callable[[Path], list[dict]], ...] = (_controllers, _regenerated, _scorecard, _engine, _fidelity,
                                                       _training, _contact, _simulators)


def build(tables: Path) -> pd.DataFrame:
    """Every question this run's tables answer, in section order (:data:`COLUMNS`, all text)."""
    rows = [r for b in BUILDERS for r in b(Path(tables))]
    df = pd.DataFrame(rows, columns=COLUMNS).sort_values("section", kind="stable").reset_index(drop=True)
    df["section"] = df.section.map(SECTIONS)  # text, as read back: "5. Fidelity", not 5
    return df


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown(df: pd.DataFrame) -> str:
    """The table as markdown, the section column a link to the section."""
    head = "| section | question | answer | number | sample |\n|---|---|---|---|---|\n"
    return head + "\n".join(f"| [{r.section}](#{anchor(r.section)}) | {_cell(r.question)} | "
                            f"**{_cell(r.answer)}** | {_cell(r.number)} | {_cell(r.sample)} |" for r in df.itertuples())


OPENING_WORDS = 120  # a section's opening paragraph at most


def opening(df: pd.DataFrame, section: str) -> str:
    """A section's opening paragraph (at most :data:`OPENING_WORDS` words; '' if it asks nothing here): its
    questions and what this run found, one sentence each, the scorecard's entries in one sentence; where the
    sentences would run longer, the first ones and a pointer to "At a glance" for the rest."""
    rows = df[df.section == SECTIONS.get(section, section)]
    card = rows[rows.table == "scorecard"]
    sentences = [f"{r.question} **{r.answer[:1].upper() + r.answer[1:]}**: {r.number} ({r.sample})."
                 for r in rows[rows.table != "scorecard"].itertuples()]
    if len(card):
        parts = [f"{r.question.split(' for ', 1)[1].rstrip('?')} {r.number.split(' comparable')[0]}"
                 for r in card.itertuples()]
        sentences.append("The paper's numbers, comparable ones reproduced: " + "; ".join(parts) + ".")
    out: list[str] = []
    for i, s in enumerate(sentences):
        rest = len(sentences) - i - 1
        tail = f" ({rest + 1} more {'answer' if rest == 0 else 'answers'}: At a glance.)"
        if len(" ".join(out + [s]).split()) + (len(tail.split()) if rest else 0) > OPENING_WORDS:
            out.append(tail.strip())
            break
        out.append(s)
    return " ".join(out)


def readme(df: pd.DataFrame, sections: tuple[str, ...] = ("01", "04", "05", "07", "08", "09", "10")) -> str:
    """The README's "Results at a glance": the rows of ``sections``, the section named instead of linked."""
    rows = df[df.section.isin([SECTIONS[s] for s in sections])]
    head = "| section | question | answer | number | sample |\n|---|---|---|---|---|\n"
    return head + "\n".join(f"| {r.section} | {_cell(r.question)} | **{_cell(r.answer)}** | "
                            f"{_cell(r.number)} | {_cell(r.sample)} |" for r in rows.itertuples())


def main(argv: list[str] | None = None) -> int:
    """``python -m hr.report.glance [TABLES]``: print the README's table from a run's tables (default
    ``data/quick/tables``)."""
    import sys

    from . import paths

    args = sys.argv[1:] if argv is None else argv
    tables = Path(args[0]) if args else paths.REPO_ROOT / "data" / "quick" / "tables"
    if not (tables / "scorecard.csv").exists():
        print(f"glance: {tables} holds no report's tables (run `python run_all.py` first)", file=sys.stderr)
        return 2
    print(readme(build(tables)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
