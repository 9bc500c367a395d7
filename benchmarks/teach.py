"""One touch per object against the paper's six corners, on the same scenes and seeds (issue 25).

    python benchmarks/teach.py --runs teach-runs.jsonl --out teach-out --chunk 4     # the next 4 runs not yet done
    python benchmarks/teach.py --runs teach-runs.jsonl --table --doc docs/accuracy.md  # the tables from the runs

Runs ``labelbot demo`` (the real service over zenoh against the simulated world) for every target of
paper_objects (all nine objects), room_objects (its two targets: one table in one go with the touch,
two sessions with the corners) and paper_workspace, seeds 0 1 2, ``--teach touch`` and ``--teach
corners``. Each finished run appends one JSON line to ``--runs`` (resumable: a run already there is not
run again; ``--chunk N`` runs at most N, so the whole benchmark goes in several short runs).

Per object:

- human time: simulated seconds from the label's end (the touch or P0 prompt) to the scan's start
  (for a table: the whole table's time divided by its objects); the proposal's CPU time, during which
  the simulated clock stands still, is added (``human_s``) and also shown apart;
- accepted on the first touch: the person's first answer to the first proposal was a thumb up, and that
  proposal was made from the first touch (after a refused first proposal the robot asks for a second
  touch; a box accepted from it is not counted);
- the proposals' 2D IoU with the truth as the person judged them (thumb up at ``touch_accept_iou``,
  0.8), and how many proposals with 2D IoU < 0.7 were accepted (target: none);
- the labels on disk after the scan (the final refit and the relabel), over the views that show at
  least 30 % of the object: corner error, 3D IoU and 2D IoU medians against the truth.

A run whose object the robot gave up on (the 3° check rejected ``[dialog] max_rejections`` rounds of its
six points) is recorded ``ok: false`` with the robot's reason as ``error`` and ``not_taught`` (name -> reason),
not as a timeout; in a table of objects the others are measured and ``not_taught`` names the one left out.
Such an object's touch still counts (``untaught``: its first answer): a touch that ended in the six points was
not accepted on the first touch, whether the run was measured or not.

Exit codes: 0 measured (targets met or not: the tables say), 1 a run failed to start, 2 bad arguments.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys
import time
from typing import Any

import numpy as np

SCENES = ("paper_objects", "room_objects", "paper_workspace")
SEEDS = (0, 1, 2)
TEACH = ("touch", "corners")
SHOWN_MIN = 0.3
BEGIN, END = "<!-- tables: benchmarks/teach.py --doc -->", "<!-- end of teach tables -->"
TARGETS = {"human_s": 12.0, "first_touch": 0.90, "corner_m": 0.015, "iou_2d": 0.95, "low_iou": 0.7, "cpu_s": 0.3}


def plan() -> list[dict[str, Any]]:
    """Every run: scene, target (None: the scene's own), seed, teach."""
    from labelbot.drivers.sim.scene import Scene
    runs = []
    for scene in SCENES:
        sc = Scene.load(scene)
        targets: list[str | None] = [o.name for o in sc.objects] if scene == "paper_objects" else [None]
        for target in targets:
            for seed in SEEDS:
                for teach in TEACH:
                    runs.append({"scene": scene, "target": target, "seed": seed, "teach": teach})
    return runs


def key(run: dict[str, Any]) -> str:
    return f"{run['scene']}:{run['target'] or '-'}:{run['seed']}:{run['teach']}"


def done_keys(path: pathlib.Path) -> set[str]:
    if not path.is_file():
        return set()
    return {key(json.loads(line)) for line in path.read_text().splitlines() if line.strip()}


def shown(view: dict) -> float:
    return (view.get("true_visibility") or 0.0) * (1.0 - (view.get("true_truncation") or 0.0))


def human_time(events: list[dict]) -> tuple[float, int]:
    """(seconds from each object's label end to its scan's start, objects taught) over the events."""
    total, objects, start = 0.0, 0, None
    for prev, e in zip([{"state": None}, *events], events):
        if e["state"] in ("touch", "P0") and prev["state"] in ("idle", "name", "clash", "more") and start is None:
            start = e["sim_s"]
        if e["state"] in ("more", "ready") and prev["state"] in ("proposal", "validate"):
            objects += 1
        if e["state"] in ("scan", "save") and prev["state"] in ("more", "ready") and start is not None:
            total += e["sim_s"] - start
            start = None
    return total, objects


def measure(result: Any, out: pathlib.Path) -> dict[str, Any]:
    """What a finished run says of each object (see the module's text)."""
    from labelbot.service.demo.report import evaluate_session, evaluate_sessions, session_targets

    truth = json.loads((out / "sim_truth.json").read_text())
    sessions = sorted({pathlib.Path(e) for e in [result.session_dir]} |
                      {p.parent for p in out.glob("*/dataset.json")})
    if len(sessions) == 1:
        report = evaluate_session(sessions[0], truth, original=False)
    else:
        targets = [o for o in truth["labels"]] or [truth["target"]]
        report = evaluate_sessions(sessions, truth, session_targets(sessions, targets), original=False)
    taught = set(truth["labels"]) or {truth["target"]}
    seconds, n = human_time(result.events)
    cpu = [e["proposal_cpu_s"] for e in result.events if e.get("proposal_cpu_s") is not None]
    objects = []
    for o in report["objects"]:
        if o["true_name"] not in taught:
            continue
        views = [v for v in o["views"] if shown(v) >= SHOWN_MIN]
        answers = truth["labels"].get(o["true_name"], {}).get("answers", [])
        objects.append({
            "name": o["true_name"], "views": len(views),
            "corner_m": _median(v["corner_error_m"] for v in views), "iou_3d": _median(v["iou_3d"] for v in views),
            "iou_2d": _median(v["iou_2d"] for v in views), "dimension_error_m": o["dimension_error_m"],
            "first_touch": first_touch(answers),
            "proposal_iou_2d": [round(a["iou_2d"], 4) for a in answers],
            "accepted_low": sum(1 for a in answers if a["accepted"] and a["iou_2d"] < TARGETS["low_iou"]),
            "touched": truth["labels"].get(o["true_name"], {}).get("touch")})
    untaught = untaught_touches(result.report.get("not_taught_answers") or {})
    n = max(n, 1)
    return {"human_sim_s": seconds / n, "human_s": (seconds + sum(cpu)) / n, "objects_taught": n,
            "proposal_cpu_s": cpu, "objects": objects, "untaught": untaught, "views": result.views,
            "sim_s": round(result.sim_s, 2)}


def first_touch(answers: list[dict[str, Any]]) -> bool:
    """The person's first answer was a thumb up to a proposal of the first touch (not of a second one)."""
    return bool(answers) and bool(answers[0]["accepted"]) and answers[0].get("attempt", 1) == 1


def untaught_touches(answers_by_name: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The touches of objects the robot gave up on: what the first-touch count needs of them."""
    return [{"name": name, "first_touch": first_touch(answers), "proposal_iou_2d": [round(a["iou_2d"], 4) for a in answers],
             "accepted_low": sum(1 for a in answers if a["accepted"] and a["iou_2d"] < TARGETS["low_iou"])}
            for name, answers in answers_by_name.items()]


def _median(values: Any) -> float | None:
    a = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.median(a)) if a else None


def run_one(run: dict[str, Any], out_root: pathlib.Path) -> dict[str, Any]:
    from labelbot.service.demo.run import NotTaught, run_demo

    out = out_root / key(run).replace(":", "_")
    if out.exists():
        shutil.rmtree(out)
    overrides = {"person": {"target": run["target"]}} if run["target"] else None
    t0 = time.monotonic()
    record: dict[str, Any] = dict(run)
    lines: list[str] = []
    try:
        result = run_demo(run["scene"], seed=run["seed"], out_dir=out, overrides=overrides, progress=lines.append,
                          max_sim_s=900, teach=run["teach"])
        record.update(ok=True, **measure(result, out))
        record["states"] = [e["state"] for e in result.events]
        # why a proposal was refused, as the robot said it
        record["refusals"] = [ln.split("]", 1)[-1].strip() for ln in lines if "I cannot propose" in ln]
        record["not_taught"] = result.report.get("not_taught") or {}
    except NotTaught as exc:   # the robot gave up on the object (the 3° check's limit) and said why: not a timeout
        record.update(ok=False, error=str(exc), not_taught=exc.given_up, untaught=untaught_touches(exc.answers))
        record["refusals"] = [ln.split("]", 1)[-1].strip() for ln in lines if "I cannot propose" in ln]
    except Exception as exc:  # noqa: BLE001 - a failed run is a result too: recorded, the next one goes on
        record.update(ok=False, error=f"{type(exc).__name__}: {exc}")
    record["wall_s"] = round(time.monotonic() - t0, 1)
    return record


def run_chunk(runs_path: pathlib.Path, out_root: pathlib.Path, chunk: int, only: str | None) -> int:
    done = done_keys(runs_path)
    todo = [r for r in plan() if key(r) not in done and (only is None or only in key(r))]
    for run in todo[:chunk]:
        record = run_one(run, out_root)
        with runs_path.open("a") as f:
            f.write(json.dumps(record) + "\n")
        status = "ok" if record["ok"] else f"FAILED: {record['error']}"
        print(f"{key(run)}: {status} ({record['wall_s']:.0f} s)", flush=True)
    print(f"{len(done) + min(chunk, len(todo))} of {len(plan())} runs done", flush=True)
    return 0


def load(runs_path: pathlib.Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in runs_path.read_text().splitlines() if line.strip()]


def _fmt(v: float | None, digits: int = 3, scale: float = 1.0, unit: str = "") -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}{unit}"


def _row(label: str, teach: str, records: list[dict[str, Any]]) -> str:
    ok = [r for r in records if r["ok"]]
    objs = [o for r in ok for o in r["objects"]]
    human = [r["human_s"] for r in ok]
    cpu = [c for r in ok for c in r["proposal_cpu_s"]]
    # every touch counts, also of an object given up on in its six points (its run not measured)
    touches = objs + [o for r in records for o in r.get("untaught", [])]
    first = [o["first_touch"] for o in touches] if teach == "touch" else []
    low = sum(o["accepted_low"] for o in touches)
    med = lambda k: _median(o[k] for o in objs)  # noqa: E731
    return (f"| {label} | {teach} | {len(ok)}/{len(records)} | {_fmt(_median(human), 1, unit=' s')} "
            f"(max {_fmt(max(human) if human else None, 1)}) | "
            f"{(f'{100 * np.mean(first):.0f} % ({sum(first)}/{len(first)})') if first else '-'} | "
            f"{low if teach == 'touch' else '-'} | {_fmt(med('corner_m'), 2, 100, ' cm')} | {_fmt(med('iou_3d'))} | "
            f"{_fmt(med('iou_2d'))} | {(_fmt(_median(cpu), 0, 1000, ' ms') + ' / ' + _fmt(max(cpu), 0, 1000)) if cpu else '-'} |")


def tables(records: list[dict[str, Any]]) -> str:
    """The markdown tables: per scene and method, then per object of paper_objects."""
    head = ("| scene | teach | runs ok | human time per object (median) | accepted on the first touch | "
            "accepted with 2D IoU < 0.7 | corner error (median) | 3D IoU | 2D IoU | CPU per proposal (median / max) |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for scene in SCENES:
        for teach in TEACH:
            sel = [r for r in records if r["scene"] == scene and r["teach"] == teach]
            if sel:
                rows.append(_row(scene, teach, sel))
    for teach in TEACH:
        sel = [r for r in records if r["teach"] == teach]
        if sel:
            rows.append(_row("**all**", teach, sel))
    per = ["\nPer object of paper_objects (over the seeds run: 'runs ok' counts them):\n",
           "| object | teach | runs ok | human time | first touch | low-IoU accepted | corner | 3D IoU | 2D IoU | CPU |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    names = sorted({r["target"] for r in records if r["scene"] == "paper_objects" and r["target"]})
    for name in names:
        for teach in TEACH:
            sel = [r for r in records if r["scene"] == "paper_objects" and r["target"] == name and r["teach"] == teach]
            if sel:
                per.append(_row(name, teach, sel))
    failed = [f"- {key(r)}: {r['error']}" for r in records if not r["ok"]]
    tail = ["\nFailed runs:", *failed] if failed else []
    return head + "\n".join(rows) + "\n" + "\n".join(per) + "\n" + "\n".join(tail) + "\n"


def write_doc(doc: pathlib.Path, text: str) -> None:
    old = doc.read_text()
    block = f"{BEGIN}\n{text}{END}"
    if BEGIN in old and END in old:
        new = old[:old.index(BEGIN)] + block + old[old.index(END) + len(END):]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    doc.write_text(new)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=pathlib.Path, default=pathlib.Path("teach-runs.jsonl"),
                   help="the results, one JSON line per run (appended; a run already there is not run again)")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("teach-out"), help="the demo runs' folders")
    p.add_argument("--chunk", type=int, default=0, help="run at most this many runs not yet done (0: none)")
    p.add_argument("--only", help="only the runs whose key (scene:target:seed:teach) contains this")
    p.add_argument("--keep", action="store_true", help="keep each run's folder (default: only the JSON line)")
    p.add_argument("--table", action="store_true", help="print the tables of the runs done")
    p.add_argument("--doc", type=pathlib.Path, help="write the tables into this markdown file (between markers)")
    args = p.parse_args(argv)
    if args.chunk < 0:
        print("teach.py: --chunk must be >= 0", file=sys.stderr)
        return 2
    if args.chunk:
        args.out.mkdir(parents=True, exist_ok=True)
        run_chunk(args.runs, args.out, args.chunk, args.only)
        if not args.keep:
            for folder in args.out.iterdir():
                if folder.is_dir():
                    shutil.rmtree(folder, ignore_errors=True)
    if args.table or args.doc:
        if not args.runs.is_file():
            print(f"teach.py: no runs in {args.runs}", file=sys.stderr)
            return 2
        text = tables(load(args.runs))
        print(text)
        if args.doc:
            write_doc(args.doc, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
