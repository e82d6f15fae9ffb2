"""``--markdown``: a benchmark's output becomes its dated section of ``docs/benchmarks.md``,
replacing its previous section and no other, before the archive of hand-written ones."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import to_markdown  # noqa: E402


def _bench(argv: list[str]) -> int:
    print("table", *argv)
    return 1 if "--fail" in argv else 0


def test_a_run_writes_its_section_with_command_commit_and_machine(tmp_path, capsys):
    doc = tmp_path / "benchmarks.md"
    doc.write_text(to_markdown.HEADER + "\n## other\n\nkept\n\n" + to_markdown.ARCHIVE + "\nold\n")
    assert to_markdown.main(_bench, ["--repeat", "2", "--markdown", str(doc)], "bench_x") == 0
    assert "table --repeat 2" in capsys.readouterr().out  # printed as usual
    text = doc.read_text()
    section = text[text.index("## bench_x") : text.index(to_markdown.ARCHIVE)]
    assert "$ python benchmarks/bench_x.py --repeat 2\ntable --repeat 2\n" in section
    assert " UTC · commit `" in section and "cores" in section and "exit 0" in section
    assert "\n## other\n\nkept\n" in text and text.endswith("\nold\n")
    # a second run replaces the section: one section per benchmark, the latest
    assert to_markdown.main(_bench, ["--fail", "--markdown", str(doc)], "bench_x") == 1
    text = doc.read_text()
    assert text.count("## bench_x") == 1 and "table --fail" in text and "--repeat 2" not in text
    assert "exit 1 (a target missed)" in text and "\n## other\n\nkept\n" in text


def test_without_the_option_nothing_is_written(tmp_path, monkeypatch):
    monkeypatch.setattr(to_markdown, "DEFAULT", tmp_path / "benchmarks.md")
    assert to_markdown.main(_bench, ["--fail"], "bench_x") == 1
    assert not (tmp_path / "benchmarks.md").exists()


def test_the_shipped_benchmarks_document_has_no_section_twice():
    text = (ROOT / "docs" / "benchmarks.md").read_text()
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    assert headings and len(headings) == len(set(headings))
    assert to_markdown.ARCHIVE.strip() in headings
