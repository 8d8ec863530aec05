"""The README's commands: every `grasp-bench` line parses with the real CLI parser, and the main
job followed by the Usage block runs in order, as written, on one scene (the only substitution)."""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from grasp_bench.cli import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"
FAST = ["--scenes", "0", "--set", "protocol.max_attempts=1"]
"""Appended to each `evaluate` line by the end-to-end tests: one scene of one attempt instead of five
scenes (the commands, their order, folders and flags are the README's)."""


def bash_blocks(section: str | None = None) -> list[str]:
    """The ```bash blocks of README.md, or of one `## section` of it."""
    text = README.read_text(encoding="utf-8")
    if section is not None:
        start = text.index(f"\n## {section}\n")
        end = text.find("\n## ", start + 1)
        text = text[start:end if end != -1 else None]
    return re.findall(r"```bash\n(.*?)```", text, flags=re.S)


OPERATORS = ("&&", ";", "||", "|")


def words_of(line: str) -> list[str]:
    """A shell line as words and operators (``&&``, ``;``), its comment dropped."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    return list(lexer)


def commands(block: str) -> list[str]:
    """The block's lines, without their comments, re-quoted (operators kept as operators)."""
    out = []
    for line in block.splitlines():
        words = words_of(line)
        if words:
            out.append(" ".join(w if w in OPERATORS else shlex.quote(w) for w in words))
    return out


def grasp_bench_argv(command: str) -> list[list[str]]:
    """The argument lists of the `grasp-bench` calls in one shell line (`.venv/bin/grasp-bench` too)."""
    calls, current = [], []
    for word in words_of(command) + [";"]:
        if word in OPERATORS:
            if current and Path(current[0]).name == "grasp-bench":
                calls.append(current[1:])
            current = []
        elif not current and word in ("do", "then"):
            continue  # a loop's body starts a command
        else:
            current.append(word)
    return calls


def test_the_readme_has_its_blocks():
    assert len(bash_blocks("Usage")) == 2, "Usage: the analytic chain, then the neural chain"
    main_job = commands(bash_blocks()[0])[0]
    assert "grasp-bench evaluate" in main_job and "download.pytorch.org/whl/cpu" in main_job
    assert "apt-get update" in main_job.split("apt-get install")[0]


def test_every_readme_command_parses_with_the_real_parser():
    parser = build_parser()
    calls = [argv for block in bash_blocks() for cmd in commands(block) for argv in grasp_bench_argv(cmd)]
    assert len(calls) >= 14
    for argv in calls:
        try:
            parser.parse_args(argv)
        except SystemExit as exc:  # argparse's way of refusing
            pytest.fail(f"README command `grasp-bench {shlex.join(argv)}` does not parse (exit {exc.code})")


def fast(command: str) -> str:
    """The command with `evaluate` limited to one scene (nothing else changes)."""
    words = shlex.split(command)
    if len(words) > 1 and Path(words[0]).name == "grasp-bench" and words[1] == "evaluate":
        words += FAST
    return shlex.join(words)


def run_in_order(lines: list[str], cwd: Path) -> list[subprocess.CompletedProcess]:
    """Run each line with bash in ``cwd`` (state such as an activated venv carries over), stopping at
    the first failure."""
    venv = Path(sys.executable).parent.parent
    (cwd / ".venv").symlink_to(venv)  # what the README's install made: its `.venv/bin/...` paths resolve
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = "/usr/bin:/bin"  # grasp-bench comes from the README's own `.venv/bin/...` or `activate`
    script, results = "set -e\n", []
    for line in lines:
        script += line + "\n"
        done = subprocess.run(["bash", "-c", script + 'echo "@@rc=$?"'], cwd=cwd, env=env, capture_output=True,
                              text=True, timeout=600)
        results.append(done)
        assert done.returncode == 0 and "@@rc=0" in done.stdout, (
            f"README line failed: {line}\nstdout:\n{done.stdout[-2000:]}\nstderr:\n{done.stderr[-2000:]}")
        # later lines rerun the earlier ones: keep only their effect on the shell (activate), not their work
        script = "set -e\n" + "".join(l + "\n" for l in lines[: lines.index(line) + 1] if "activate" in l)
    return results


def test_the_main_job_then_the_usage_block_run_in_order(tmp_path):
    """What a newcomer types: the main job's command (its install already done), then Usage's lines.
    About 50 s on the busy 2-core machine, most of it the seven processes starting."""
    main_job = [c for c in commands(bash_blocks()[0])[0].split(" && ") if "grasp-bench" in c]
    assert len(main_job) == 1
    usage = commands(bash_blocks("Usage")[0])
    results = run_in_order([fast(c) for c in main_job + usage], tmp_path)
    printed = "".join(r.stdout for r in results)
    assert "| delicate-0 |" in printed
    assert (tmp_path / "out" / "scene2" / "preview.png").is_file()
    for run in ("antipodal", "oracle", "ap-floating"):
        assert (tmp_path / "out" / run / "summary.json").is_file()
    assert "argv[0]=" not in printed  # PyBullet's connect banner is filtered
    show = next(r for r, c in zip(results, main_job + usage) if c.startswith("grasp-bench show"))
    assert "`antipodal` (out/antipodal)" in show.stdout and "seeds 0" in show.stdout
    assert "| **success rate** |" in printed and "paper: FineGrasp (real FR3)" in printed  # show --paper


@pytest.mark.slow
def test_the_neural_chain_runs_in_order(tmp_path):
    """Usage's second block with the sizes cut down (dataset, training steps, evaluation: one scene)."""
    shrink = {"--scenes": "1", "--views": "1", "--steps": "2", "--max-minutes": "5"}
    lines = []
    for command in commands(bash_blocks("Usage")[1]):
        words = shlex.split(command)
        if "pip" in Path(words[0]).name:
            continue  # the `neural` extra is in the test install already
        words = [shrink.get(words[i - 1], w) if i else w for i, w in enumerate(words)]
        if words[:2] == ["grasp-bench", "dataset"]:
            words += ["--objects", "2", "--label-points", "64"]
        if words[:2] == ["grasp-bench", "train"]:
            words += ["--num-points", "2000", "--num-seeds", "64", "--batch-size", "1"]
        lines.append(fast(shlex.join(words)))
    results = run_in_order([". .venv/bin/activate", *lines], tmp_path)
    assert (tmp_path / "out" / "gsnet" / "summary.json").is_file()
    printed = "".join(r.stdout + r.stderr for r in results)
    assert "is_fx_tracing" not in printed and "argv[0]=" not in printed  # torch's and PyBullet's noise
