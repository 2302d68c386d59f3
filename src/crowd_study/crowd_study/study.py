"""study: the user study's statistics over a folder of game sessions (the paper's tables and plots).

    python -m crowd_study.study SESSIONS [--out DIR] [--phase part1] [--groups A,B]
        [--figure length] [--alternative two-sided] [--ratings ratings.csv --target-column ...]

Each session folder holds ``session.yaml`` (participant, group, self-reported P, E, N, the
player's track id, the phases) and ``bag/``. A participant's estimate is the estimator's
belief about the player at the end of ``--phase`` (default part I: "moving as in daily life";
the belief has also seen the trial before it). Written to ``--out`` (default
``SESSIONS/study``) and printed:

- ``participants.csv``: per session the self-report and its category, the estimate and its
  category, the estimate's length |phi_hat|, the final belief entropy, observations, counters;
- ``entropy.csv`` and ``entropy.png``: belief entropy over time per participant;
- ``tables.md`` and ``study.json``: Spearman rho of estimated vs self-reported P, E, N (each
  and overall, one-sided p for a positive correlation), 3-category accuracy, weighted F1 and
  the confusion matrix (also the paper's two classes: aggressive when mean(P, E) > N), a
  Mann-Whitney U between two groups on a per-participant figure, and ICCs: across sessions
  of one participant (when some played more than once) and of a raters' CSV;
- ``correlation.png``, ``confusion.png``, ``groups.png``.

Statistics come from scipy (Spearman, Mann-Whitney U), scikit-learn (accuracy, weighted F1,
confusion matrix) and pingouin (ICC).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from crowd_bags import bag
from crowd_tools import plots
from scipy.stats import mannwhitneyu, spearmanr
from sklearn.metrics import accuracy_score, confusion_matrix, f1_score
from crowd_tools.evaluate import write_csv
from crowd_tools.run_data import BELIEFS
from personality_estimator import personality
from personality_estimator.units import DT_S

from .session import BAG_DIR, SESSION_FILE, SessionError, read_session

CATEGORIES = personality.CATEGORY_NAMES
TWO_CLASSES = ("aggressive", "shy")
FIGURES = ("length", "final_entropy", "targets", "collisions", "score")
ALTERNATIVES = ("two-sided", "less", "greater")
EXIT_BAD_INPUT = 2


class StudyError(ValueError):
    """Input the study cannot use; the message is one line naming the folder, file or column."""


@dataclass(frozen=True)
class SessionResult:
    """One session's participant, self-report and estimate."""

    folder: Path
    participant_id: str
    group: str
    self_report: np.ndarray        # (3,)
    estimate: np.ndarray           # (3,), NaN when the player was never scored
    final_entropy: float
    num_updates: int
    counters: dict[str, int]       # targets, collisions, score of the chosen phase
    entropy_t: np.ndarray          # (T,) s
    entropy: np.ndarray            # (T,) nats

    @property
    def scored(self) -> bool:
        return bool(np.all(np.isfinite(self.estimate)))

    def figure(self, name: str) -> float:
        if name == "length":
            return float(np.linalg.norm(self.estimate))
        if name == "final_entropy":
            return self.final_entropy
        return float(self.counters[name])


def two_class(pen: np.ndarray) -> np.ndarray:
    """The paper's split (n, 3) -> (n,) names: aggressive when mean(P, E) > N, else shy."""
    pen = np.asarray(pen, dtype=float).reshape(-1, 3)
    return np.where(pen[:, :2].mean(axis=1) > pen[:, 2], TWO_CLASSES[0], TWO_CLASSES[1])


def category(pen: np.ndarray) -> np.ndarray:
    """The project's 3 categories (n, 3) -> (n,) names: the nearest named personality."""
    names: np.ndarray = np.array(CATEGORIES)[personality.classify(np.asarray(pen, dtype=float).reshape(-1, 3))]
    return names


def load_session(folder: Path, phase: str) -> SessionResult:
    """A session's participant (session file) and the belief about the player (bag)."""
    data = read_session(folder)
    bag_path = folder / BAG_DIR
    if not bag_path.exists():
        raise StudyError(f"{folder}: no bag/ beside {SESSION_FILE}")
    phases = {p["name"]: p for p in data["phases"]}
    if phase not in phases:
        raise StudyError(f"{folder}: no phase {phase!r} in the session (it has {', '.join(phases) or 'none'})")
    end_s = float(phases[phase]["end_s"])
    player = int(data["player_track_id"])
    report = data["self_report"]
    try:
        self_report = np.array([float(report[k]) for k in ("p", "e", "n")])
    except (KeyError, TypeError, ValueError):
        raise StudyError(f"{folder / SESSION_FILE}: self_report needs numbers p, e, n") from None
    times, entropies, estimate, updates = [], [], np.full(3, np.nan), 0
    final_entropy = float("nan")
    for _, _, msg in bag.read_messages(bag_path, [BELIEFS]):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        for belief in msg.beliefs:
            if belief.track_id != player:
                continue
            times.append(t)
            entropies.append(float(belief.entropy_nats))
            if t <= end_s + 1e-6 and belief.num_updates > 0:
                pen = belief.expected_pen
                estimate = np.array([pen.p, pen.e, pen.n])
                final_entropy, updates = float(belief.entropy_nats), int(belief.num_updates)
    chosen = phases[phase]
    return SessionResult(folder, str(data["participant_id"]), str(data["group"] or ""), self_report, estimate,
                         final_entropy, updates, {k: int(chosen.get(k, 0)) for k in ("targets", "collisions", "score")},
                         np.array(times), np.array(entropies))


def find_sessions(root: Path) -> list[Path]:
    """Every folder under `root` (itself included) that holds a session file, sorted."""
    if not root.is_dir():
        raise StudyError(f"{root}: no such folder of sessions")
    folders = sorted({p.parent for p in root.rglob(SESSION_FILE)})
    if not folders:
        raise StudyError(f"{root}: no session ({SESSION_FILE}) in it")
    return folders


def correlations(results: Sequence[SessionResult]) -> dict[str, dict[str, float]]:
    """Spearman rho and one-sided p (H1: positive) of estimate vs self-report per factor and overall."""
    estimated = np.array([r.estimate for r in results]).reshape(-1, 3)
    reported = np.array([r.self_report for r in results]).reshape(-1, 3)
    out = {}
    for i, name in enumerate(("P", "E", "N")):
        out[name] = _spearman(estimated[:, i], reported[:, i])
    out["overall"] = _spearman(estimated.ravel(), reported.ravel())   # the paper's: all 3n pairs
    return out


def _spearman(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return {"rho": float("nan"), "p_one_sided": float("nan"), "n": int(len(x))}
    result = spearmanr(x, y, alternative="greater")
    return {"rho": float(result.statistic), "p_one_sided": float(result.pvalue), "n": int(len(x))}


def classification(results: Sequence[SessionResult], labels: Sequence[str],
                   classify: Any) -> dict[str, Any]:
    """Accuracy, weighted F1 and the confusion matrix (rows: self-reported, columns: estimated)."""
    truth = classify(np.array([r.self_report for r in results]))
    predicted = classify(np.array([r.estimate for r in results]))
    return {"labels": list(labels), "n": len(results),
            "accuracy": float(accuracy_score(truth, predicted)),
            "weighted_f1": float(f1_score(truth, predicted, labels=list(labels), average="weighted", zero_division=0)),
            "confusion": confusion_matrix(truth, predicted, labels=list(labels)).tolist()}


def group_test(results: Sequence[SessionResult], groups: Sequence[str] | None, figure: str,
               alternative: str) -> dict[str, Any] | None:
    """Mann-Whitney U of a per-participant figure between two groups (None with fewer than two groups)."""
    present = sorted({r.group for r in results})
    if groups is None:
        if len(present) != 2:
            return None
        groups = present
    missing = [g for g in groups if g not in present]
    if missing:
        raise StudyError(f"--groups: no scored session of group {missing[0]!r} (groups: {', '.join(present) or 'none'})")
    a = np.array([r.figure(figure) for r in results if r.group == groups[0]])
    b = np.array([r.figure(figure) for r in results if r.group == groups[1]])
    test = mannwhitneyu(a, b, alternative=alternative)
    return {"figure": figure, "groups": list(groups), "n": [len(a), len(b)], "median": [float(np.median(a)), float(np.median(b))],
            "U": float(test.statistic), "p": float(test.pvalue), "alternative": alternative}


def icc(frame: Any, targets: str, raters: str, ratings: str) -> list[dict[str, Any]]:
    """pingouin's six ICC forms of a long table (one row per target and rater)."""
    import pingouin   # here: its import takes seconds and only the ICC needs it

    table = pingouin.intraclass_corr(data=frame, targets=targets, raters=raters, ratings=ratings, nan_policy="omit")
    return [{"type": str(row["Type"]), "ICC": float(row["ICC"]), "F": float(row["F"]), "p": float(row["pval"]),
             "CI95": [float(v) for v in row["CI95"]]} for _, row in table.iterrows()]


def ratings_icc(path: Path, target: str, rater: str, rating: str) -> list[dict[str, Any]]:
    """ICC of a raters' CSV (e.g. the video questionnaire: which clip, who rated it, the rating)."""
    import pandas

    try:
        frame = pandas.read_csv(path)
    except (OSError, ValueError) as err:
        raise StudyError(f"{path}: cannot read the ratings: {err}") from None
    for column in (target, rater, rating):
        if column not in frame.columns:
            raise StudyError(f"{path}: no column {column!r} (columns: {', '.join(map(str, frame.columns))})")
    if frame[target].nunique() < 2 or frame[rater].nunique() < 2:
        raise StudyError(f"{path}: an ICC needs at least 2 targets and 2 raters")
    try:
        frame[rating] = frame[rating].astype(float)
    except ValueError:
        raise StudyError(f"{path}: column {rating!r} holds a value that is not a number") from None
    return icc(frame, target, rater, rating)


def sessions_icc(results: Sequence[SessionResult], figure: str) -> list[dict[str, Any]] | None:
    """ICC of a figure across the sessions of each participant (the paper's consistency across games);
    None unless at least 2 participants played at least 2 sessions."""
    import pandas

    by_participant: dict[str, list[float]] = {}
    for r in results:
        by_participant.setdefault(r.participant_id, []).append(r.figure(figure))
    repeated = {k: v for k, v in by_participant.items() if len(v) >= 2}
    if len(repeated) < 2:
        return None
    rows = [{"participant": k, "session": i, "value": v} for k, values in repeated.items() for i, v in enumerate(values)]
    return icc(pandas.DataFrame(rows), "participant", "session", "value")


def _fmt(value: float, digits: int = 3) -> str:
    return "n/a" if not np.isfinite(value) else f"{value:.{digits}f}"


def _p(value: float) -> str:
    return "n/a" if not np.isfinite(value) else f"{value:.2g}"


def tables_text(report: dict[str, Any]) -> str:
    """The study's tables as Markdown."""
    lines = [f"# User study: {report['sessions']} sessions, {report['scored']} with a belief about the player "
             f"(estimate at the end of {report['phase']})", "",
             "| factor | Spearman rho | p (one-sided, rho > 0) | n |", "|---|---|---|---|"]
    for name, row in report["spearman"].items():
        lines.append(f"| {name} | {_fmt(row['rho'])} | {_p(row['p_one_sided'])} | {row['n']} |")
    for key, title in (("categories", "3 categories (nearest named personality)"),
                       ("two_classes", "2 classes (aggressive when mean(P, E) > N)")):
        c = report[key]
        lines += ["", f"{title}: accuracy {_fmt(c['accuracy'])}, weighted F1 {_fmt(c['weighted_f1'])}, n {c['n']}", "",
                  "| self-reported \\ estimated | " + " | ".join(c["labels"]) + " |",
                  "|---|" + "---|" * len(c["labels"])]
        lines += [f"| {label} | " + " | ".join(str(v) for v in row) + " |" for label, row in zip(c["labels"], c["confusion"])]
    g = report.get("mann_whitney")
    lines.append("")
    if g is None:
        lines.append("Mann-Whitney U: needs two groups (--groups A,B)")
    else:
        lines.append(f"Mann-Whitney U on {g['figure']}, {g['groups'][0]} (n {g['n'][0]}, median {_fmt(g['median'][0])}) vs "
                     f"{g['groups'][1]} (n {g['n'][1]}, median {_fmt(g['median'][1])}): U = {g['U']:.1f}, "
                     f"p = {_p(g['p'])} ({g['alternative']})")
    for key, title in (("icc_sessions", "ICC across each participant's sessions"), ("icc_ratings", "ICC of the ratings")):
        rows = report.get(key)
        if rows:
            lines += ["", f"{title}:", "", "| type | ICC | F | p | CI95 |", "|---|---|---|---|---|"]
            lines += [f"| {r['type']} | {_fmt(r['ICC'])} | {_fmt(r['F'], 2)} | {_p(r['p'])} | "
                      f"{_fmt(r['CI95'][0], 2)}..{_fmt(r['CI95'][1], 2)} |" for r in rows]
    return "\n".join(lines) + "\n"


def write_plots(results: Sequence[SessionResult], report: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib.pyplot as plt   # plots chose the Agg backend on import

    paths = []
    scored = [r for r in results if r.scored]
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.4))
    for i, (ax, name) in enumerate(zip(axes, ("P", "E", "N"))):
        ax.scatter([r.self_report[i] for r in scored], [r.estimate[i] for r in scored], s=18)
        ax.set_xlabel(f"self-reported {name}")
        ax.set_ylabel(f"estimated {name}")
        ax.set_title(f"rho {_fmt(report['spearman'][name]['rho'], 2)}", fontsize=9)
        ax.grid(alpha=0.3)
    paths.append(_save(fig, out / "correlation.png"))
    c = report["categories"]
    fig, ax = plt.subplots(figsize=(4, 3.6))
    ax.imshow(np.array(c["confusion"]), cmap="Blues")
    for (row, col), value in np.ndenumerate(np.array(c["confusion"])):
        ax.text(col, row, str(value), ha="center", va="center")
    ax.set_xticks(range(len(c["labels"])), c["labels"])
    ax.set_yticks(range(len(c["labels"])), c["labels"])
    ax.set_xlabel("estimated")
    ax.set_ylabel("self-reported")
    paths.append(_save(fig, out / "confusion.png"))
    bands = [plots.Band(r.participant_id, r.entropy_t / DT_S, r.entropy) for r in results if len(r.entropy)]
    paths.append(plots.over_time(bands, out / "entropy.png", "belief entropy about the player (nats)",
                                 "belief entropy over time (model steps of 0.25 s)"))
    g = report.get("mann_whitney")
    if g is not None:
        fig, ax = plt.subplots(figsize=(4, 3.4))
        ax.boxplot([[r.figure(g["figure"]) for r in scored if r.group == name] for name in g["groups"]])
        ax.set_xticks([1, 2], g["groups"])
        ax.set_ylabel(g["figure"])
        ax.set_title(f"Mann-Whitney U p = {_p(g['p'])}", fontsize=9)
        paths.append(_save(fig, out / "groups.png"))
    return paths


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=plots.DPI)
    plt.close(fig)
    return path


def run_study(root: Path, out: Path, phase: str = "part1", groups: Sequence[str] | None = None, figure: str = "length",
              alternative: str = "two-sided", ratings: tuple[Path, str, str, str] | None = None) -> dict[str, Any]:
    """Every statistic over the sessions under `root`, written to `out`; returns the report."""
    if figure not in FIGURES:
        raise StudyError(f"--figure: {figure!r} is not one of {', '.join(FIGURES)}")
    if alternative not in ALTERNATIVES:
        raise StudyError(f"--alternative: {alternative!r} is not one of {', '.join(ALTERNATIVES)}")
    results, unfinished = [], []
    for folder in find_sessions(root):
        try:
            if not read_session(folder).get("finished"):
                unfinished.append(folder.name)   # stopped early: its phases are not what the protocol says
                continue
            results.append(load_session(folder, phase))
        except (SessionError, bag.BagError) as err:
            raise StudyError(str(err)) from None
    scored = [r for r in results if r.scored]
    if not scored:
        raise StudyError(f"{root}: the estimator never scored the player in any of {len(results)} finished sessions"
                         + (f" ({len(unfinished)} unfinished left out)" if unfinished else ""))
    report: dict[str, Any] = {
        "sessions": len(results), "scored": len(scored), "phase": phase, "unfinished": unfinished,
        "not_scored": [r.participant_id for r in results if not r.scored],
        "spearman": correlations(scored),
        "categories": classification(scored, CATEGORIES, category),
        "two_classes": classification(scored, TWO_CLASSES, two_class),
        "mann_whitney": group_test(scored, groups, figure, alternative),
        "icc_sessions": sessions_icc(scored, figure),
        "icc_ratings": ratings_icc(*ratings) if ratings is not None else None,
    }
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "participants.csv", {
        "participant_id": np.array([r.participant_id for r in results]), "group": np.array([r.group for r in results]),
        "session": np.array([r.folder.name for r in results]),
        **{f"self_{k}": np.array([r.self_report[i] for r in results]) for i, k in enumerate("pen")},
        **{f"est_{k}": np.array([r.estimate[i] for r in results]) for i, k in enumerate("pen")},
        "self_category": category(np.array([r.self_report for r in results])),
        "est_category": np.array([category(r.estimate)[0] if r.scored else "" for r in results]),
        "length": np.array([r.figure("length") for r in results]),
        "final_entropy": np.array([r.final_entropy for r in results]),
        "num_updates": np.array([r.num_updates for r in results]),
        **{k: np.array([r.counters[k] for r in results]) for k in ("targets", "collisions", "score")},
    })
    with (out / "entropy.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["participant_id", "session", "t_s", "entropy_nats"])
        for r in results:
            writer.writerows([r.participant_id, r.folder.name, f"{t:.3f}", f"{h:.6g}"] for t, h in zip(r.entropy_t, r.entropy))
    text = tables_text(report)
    (out / "tables.md").write_text(text)
    (out / "study.json").write_text(json.dumps(report, indent=2))
    report["plots"] = [str(p) for p in write_plots(results, report, out)]
    report["text"] = text
    return report


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="study", description=__doc__.split("\n\n")[0])
    parser.add_argument("sessions", type=Path, help="folder of session folders (each: session.yaml, bag/)")
    parser.add_argument("--out", type=Path, help="where the tables and plots go (default SESSIONS/study)")
    parser.add_argument("--phase", default="part1", help="the estimate is the belief at this phase's end (default part1)")
    parser.add_argument("--groups", help="the two groups of the Mann-Whitney U, 'A,B' (default: the two present)")
    parser.add_argument("--figure", default="length", choices=FIGURES, help="per-participant figure the groups are compared on")
    parser.add_argument("--alternative", default="two-sided", choices=ALTERNATIVES, help="Mann-Whitney U's alternative")
    parser.add_argument("--ratings", type=Path, help="a raters' CSV for the ICC (one row per target and rater)")
    parser.add_argument("--target-column", default="target", help="ratings CSV: what was rated (default target)")
    parser.add_argument("--rater-column", default="rater", help="ratings CSV: who rated (default rater)")
    parser.add_argument("--rating-column", default="rating", help="ratings CSV: the rating (default rating)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    groups = None
    if args.groups is not None:
        groups = [g.strip() for g in args.groups.split(",")]
        if len(groups) != 2 or not all(groups):
            print(f"study: --groups: expected two names 'A,B', got {args.groups!r}", file=sys.stderr)
            return EXIT_BAD_INPUT
    ratings = (args.ratings, args.target_column, args.rater_column, args.rating_column) if args.ratings else None
    out = args.out or args.sessions / "study"
    try:
        report = run_study(args.sessions, out, args.phase, groups, args.figure, args.alternative, ratings)
    except StudyError as err:
        print(f"study: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(report["text"], end="")
    print(f"written to {out}: participants.csv, entropy.csv, tables.md, study.json, "
          + ", ".join(Path(p).name for p in report["plots"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
