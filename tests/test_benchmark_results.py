"""benchmarks/_results.py: each RESULTS.md section names the code that gave its numbers."""

from __future__ import annotations

import importlib
import subprocess
import threading
import time

import pytest

from tests.robot_app.app_helpers import REPO


@pytest.fixture
def results(tmp_path, monkeypatch):
    """benchmarks/_results.py pointed at a fresh git checkout in tmp_path with one commit."""
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    module = importlib.import_module("_results")
    repo = tmp_path / "repo"
    (repo / "benchmarks").mkdir(parents=True)
    (repo / "code.py").write_text("x = 1\n")
    (repo / "benchmarks" / "RESULTS.md").write_text(module.HEADER)

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                              capture_output=True, text=True, check=True).stdout.strip()

    git("init", "-q")
    git("add", ".")
    git("commit", "-qm", "first")
    monkeypatch.setattr(module, "REPO", repo)
    monkeypatch.setattr(module, "RESULTS", repo / "benchmarks" / "RESULTS.md")
    monkeypatch.setattr(module, "CODE_AT_START", module.code_version())  # as if the benchmark started now
    return module, repo, git("rev-parse", "--short", "HEAD")


def test_a_section_names_the_commit_and_whether_the_code_differs_from_it(results):
    module, repo, commit = results
    module.write_section("demo", ["- 1 number"], command="python benchmarks/demo.py")
    text = module.RESULTS.read_text()
    assert f"- code: {commit}\n" in text and "- 1 number" in text
    # neither the section just written nor a document is a code change
    (repo / "README.md").write_text("words\n")
    assert module.code_version() == commit
    subprocess.run(["git", "-C", str(repo), "add", "README.md"], check=True)
    assert module.code_version() == commit
    (repo / "code.py").write_text("x = 2\n")
    assert module.code_version() == f"{commit} + uncommitted changes"


def test_a_section_names_the_code_the_benchmark_started_with(results):
    module, repo, commit = results
    (repo / "code.py").write_text("x = 2\n")  # edited while the benchmark runs
    module.write_section("demo", ["- 1 number"], command="python benchmarks/demo.py")
    assert f"- code: {commit}\n" in module.RESULTS.read_text()


def test_benchmarks_writing_at_once_keep_every_section(results, monkeypatch):
    module, _, _ = results
    write = module.atomic_write_text

    def slow_write(path, text):  # widens the read -> write window that a second writer could fall into
        time.sleep(0.02)
        write(path, text)

    monkeypatch.setattr(module, "atomic_write_text", slow_write)
    writers = [threading.Thread(target=module.write_section, args=(f"bench_{i}", [f"- number {i}"], "python b.py"))
               for i in range(6)]
    for w in writers:
        w.start()
    for w in writers:
        w.join()
    text = module.RESULTS.read_text()
    assert all(f"<!-- BEGIN bench_{i} -->" in text and f"- number {i}\n" in text for i in range(6))


def test_outside_a_git_checkout_the_code_is_unknown(results, tmp_path, monkeypatch):
    module, _, _ = results
    monkeypatch.setattr(module, "REPO", tmp_path / "nowhere")
    assert module.code_version() == "unknown"


def test_median_times_interleaves_the_calls_and_keeps_the_last_result(results):
    module, _, _ = results
    calls = []

    def sleeper():
        calls.append("sleep")
        time.sleep(0.02)
        return len(calls)

    def counter():
        calls.append("count")
        return sum(range(10_000))

    timed = module.median_times({"sleep": sleeper, "count": counter}, runs=3)
    assert calls == ["sleep", "count"] * 4  # one warm-up round, then three rounds taking turns
    assert timed["sleep"].result == 7 and timed["count"].result == sum(range(10_000))
    assert timed["sleep"].wall_s >= 0.02 and timed["sleep"].cpu_s < 0.01  # sleeping costs no CPU
    calls.clear()
    assert module.median_times({"count": counter}, runs=2, warmup=False)["count"].cpu_s >= 0
    assert calls == ["count", "count"]
