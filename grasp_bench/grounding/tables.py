"""The grounding suites' metrics and tables, in the layouts of the FineGrasp paper's Tables IV and V.

Counted from the episode rows alone (one episode = one trial): a trial whose grounding failed is
excluded from the success rate and counted beside it, as the paper does. Object grounding: one row per
scene with its object count and prompt; part grounding: one row per object with its part prompt. Cells
are ``successes/trials``, with ``+k gf`` when k trials of the scene were excluded.
"""

from __future__ import annotations

from grasp_bench.protocol.metrics import Rate

__all__ = ["grounding_metrics", "grounding_table", "is_grounding_run"]


def is_grounding_run(metrics: dict) -> bool:
    """True for the metrics of a run on a grounding suite (``compute_metrics`` adds ``grounding``)."""
    return "grounding" in metrics


def grounding_metrics(episodes: list[dict]) -> dict:
    """Per scene (by scene name) and in total: successes, trials that count, grounding failures, and the
    scene's prompt and object counts, from finished-episode rows of a grounding suite."""
    per_scene: dict[str, dict] = {}
    for e in episodes:
        cell = per_scene.setdefault(e["scene_name"], {"prompt": e["prompt"]["text"],
                                                      "object": e["prompt"]["object"], "objects": [], "successes": 0,
                                                      "trials": 0, "grounding_failures": 0})
        cell["objects"] = sorted(set(cell["objects"]) | {int(e["objects_initial"])})
        if e.get("grounding_failed"):
            cell["grounding_failures"] += 1
        else:
            cell["trials"] += int(e["attempts"])
            cell["successes"] += int(e["successes"])
    total = Rate(sum(c["successes"] for c in per_scene.values()), sum(c["trials"] for c in per_scene.values()))
    return {"per_scene": dict(sorted(per_scene.items(), key=lambda kv: _scene_order(kv[0]))),
            "success_rate": total.to_dict(),
            "grounding_failures": sum(c["grounding_failures"] for c in per_scene.values())}


def _scene_order(name: str) -> tuple:
    head, _, index = name.rpartition("-")
    return (head, int(index)) if index.isdigit() else (name, 0)


def grounding_table(columns: list[tuple[str, dict]]) -> str:
    """A Markdown table from (column label, metrics dict with ``grounding``) pairs: the paper's layout."""
    labels = [label for label, _ in columns]
    grounding = [m["grounding"] for _, m in columns]
    scenes = sorted({s for g in grounding for s in g["per_scene"]}, key=_scene_order)
    part = all(s.startswith("part-grounding") for s in scenes)
    head = ["object", "part prompt"] if part else ["scene", "objects", "object prompt"]
    lines = ["| " + " | ".join(head + labels) + " |", "|" + "---|" * (len(head) + len(labels))]
    for scene in scenes:
        cells = [g["per_scene"].get(scene) for g in grounding]
        known = next(c for c in cells if c is not None)
        index = scene.rpartition("-")[2]
        lead = [known["object"], known["prompt"]] if part else [
            str(int(index) + 1) if index.isdigit() else scene,
            "/".join(str(n) for n in known["objects"]), known["prompt"]]
        shown = []
        for c in cells:
            if c is None:
                shown.append("-")
                continue
            text = f"{c['successes']}/{c['trials']}"
            shown.append(text + (f" (+{c['grounding_failures']} gf)" if c["grounding_failures"] else ""))
        lines.append("| " + " | ".join(lead + shown) + " |")
    pad = " | " * (len(head) - 1)
    lines.append(f"| **success rate**{pad}| " + " | ".join(Rate.from_dict(g["success_rate"]).text() for g in grounding) + " |")
    lines.append(f"| grounding failures (excluded){pad}| " + " | ".join(str(g["grounding_failures"]) for g in grounding) + " |")
    return "\n".join(lines) + "\n"
