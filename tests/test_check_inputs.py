"""tests/check-inputs.sh, the digest that decides whether the test command runs the Vulkan
learner's check: it moves with every file the check reads and with the check's command,
and with nothing else."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from support import ROOT

COMMAND = ["cargo", "clippy", "-p", "learner", "--features", "vulkan"]


def digest(repo: Path, command: list[str] = COMMAND, **env: str) -> str:
    r = subprocess.run(
        [str(repo / "tests" / "check-inputs.sh"), *command],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **env},
    )
    assert r.returncode == 0, r.stderr
    (line,) = r.stdout.split()
    assert len(line) == 64
    return line


def git(repo: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


def test_the_digest_follows_the_checks_inputs_only(tmp_path):
    repo = tmp_path / "repo"
    for path in ["Cargo.toml", "Cargo.lock", "proto/a.proto", "learner/src/main.rs"]:
        (repo / path).parent.mkdir(parents=True, exist_ok=True)
        (repo / path).write_text(f"{path}\n")
    (repo / "replay").mkdir()
    (repo / "replay" / "lib.rs").write_text("replay\n")
    (repo / ".gitignore").write_text("/learner/target/\n")
    (repo / "tests").mkdir()
    shutil.copy(ROOT / "tests" / "check-inputs.sh", repo / "tests")
    git(repo, "init", "-q")
    git(repo, "add", ".")
    first = digest(repo)
    assert digest(repo) == first

    # Outside the inputs: the replay crate, an ignored file.
    (repo / "replay" / "lib.rs").write_text("replay, changed\n")
    (repo / "learner" / "target").mkdir()
    (repo / "learner" / "target" / "out").write_text("build output\n")
    assert digest(repo) == first

    seen = {first}
    for change in [
        lambda: (repo / "learner" / "src" / "main.rs").write_text("changed, uncommitted\n"),
        lambda: (repo / "learner" / "src" / "new.rs").write_text("untracked\n"),
        lambda: (repo / "proto" / "a.proto").write_text("changed\n"),
        lambda: (repo / "Cargo.lock").write_text("another lock\n"),
        lambda: (repo / "Cargo.toml").unlink(),
        lambda: (repo / "clippy.toml").write_text("msrv = '1.95'\n"),
        lambda: (repo / ".cargo").mkdir() or (repo / ".cargo" / "config.toml").write_text("\n"),
    ]:
        change()
        now = digest(repo)
        assert now not in seen
        seen.add(now)
    assert digest(repo, [*COMMAND, "--", "-D", "warnings"]) not in seen
    assert digest(repo, RUSTFLAGS="-C target-cpu=native") not in seen


def test_without_git_it_fails_and_prints_no_digest(tmp_path):
    (tmp_path / "tests").mkdir()
    shutil.copy(ROOT / "tests" / "check-inputs.sh", tmp_path / "tests")
    r = subprocess.run(
        [str(tmp_path / "tests" / "check-inputs.sh"), *COMMAND],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "GIT_CEILING_DIRECTORIES": str(tmp_path.parent)},
    )
    assert r.returncode != 0
    assert r.stdout == ""
    assert "not a git repository" in r.stderr
