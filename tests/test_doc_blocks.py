"""``benchmarks.doc_blocks``: every generated table a README quotes is what its committed results
give, and ``--write`` rewrites a stale one and nothing else."""

from __future__ import annotations

import pytest

from benchmarks import bandit_protocol_results, doc_blocks

BLOCKS = doc_blocks.blocks()


@pytest.mark.docs
@pytest.mark.parametrize("name", sorted(BLOCKS))
def test_each_quoted_block_is_what_its_committed_results_give(name):
    """A table edited by hand, or left stale by a re-run or by a change to the code that prints
    it (another bandit replay, another statistic), fails here; ``python -m benchmarks.doc_blocks
    --write`` mends it."""
    doc, render = BLOCKS[name]
    assert doc_blocks.quoted(doc.read_text(), name).strip() == render().strip()


def test_every_committed_result_has_its_block():
    names = set(BLOCKS)
    assert {"headline", "regime-map", "results", "demo", "quick-sweep"} <= names
    assert {f"bandit-protocol:{n}" for n in bandit_protocol_results.load()} <= names


def test_a_flipped_outcome_changes_the_protocol_block():
    """The check can fail: one outcome of a committed protocol table changes its block."""
    records = bandit_protocol_results.load()["paper"]
    before = bandit_protocol_results.markdown(records)
    t = records[0]["table"]["1"]
    records[0]["table"]["1"] = ("1" if t[0] == "0" else "0") + t[1:]
    assert bandit_protocol_results.markdown(records) != before


def test_replace_touches_only_its_block():
    text = "intro\n<!-- a:begin -->\nold\n<!-- a:end -->\nmid\n"
    text += "<!-- b:begin -->\nkeep\n<!-- b:end -->\n"
    out = doc_blocks.replace(text, "a", "| new |\n")
    assert out == text.replace("old", "| new |")
    assert doc_blocks.quoted(out, "b") == "keep\n"


def test_a_missing_or_doubled_block_is_named():
    with pytest.raises(ValueError, match=r"one '<!-- demo:begin -->' block, found 0"):
        doc_blocks.quoted("no blocks here", "demo")
    twice = "<!-- x:begin -->\n1\n<!-- x:end -->\n" * 2
    with pytest.raises(ValueError, match="found 2"):
        doc_blocks.replace(twice, "x", "2")


def test_write_mends_a_stale_block_and_check_fails_on_it(tmp_path, monkeypatch, capsys):
    """On copies of the two READMEs: a hand-edited demo block makes the check exit 1 naming it;
    ``--write`` restores the generated text, leaves every other byte, and the check passes."""
    copies = {}
    for attr in ("README", "BENCH_README"):
        src = getattr(doc_blocks, attr)
        dst = tmp_path / f"{attr}.md"
        dst.write_text(src.read_text())
        copies[attr] = dst
        monkeypatch.setattr(doc_blocks, attr, dst)
    monkeypatch.setattr(doc_blocks, "REPO", tmp_path)
    bench = copies["BENCH_README"]
    good = bench.read_text()
    body = doc_blocks.quoted(good, "demo")
    edited = good.replace(body, body.replace("|", "!", 3), 1)
    assert edited != good
    bench.write_text(edited)
    assert doc_blocks.main([]) == 1
    out = capsys.readouterr().out
    assert "stale    BENCH_README.md  demo" in out and "current  README.md  headline" in out
    assert doc_blocks.main(["--write"]) == 0
    assert bench.read_text() == good
    assert doc_blocks.main([]) == 0


def test_the_documented_results_columns_are_the_sweeps():
    """benchmarks/README.md lists every column of ``results.csv`` (it went stale once)."""
    import re
    from pathlib import Path

    from benchmarks.sweep_jobs import RESULT_COLUMNS

    text = (Path(__file__).resolve().parents[1] / "benchmarks" / "README.md").read_text()
    bullet = text.split("- `results.csv`:", 1)[1].split("\n- ", 1)[0]
    named = re.findall(r"`([a-z_]+)`", bullet)
    words = re.findall(r"[a-z_]+", bullet.split("every trial of every arm:", 1)[1].split("(", 1)[0])
    documented = set(named) | set(words)
    assert set(RESULT_COLUMNS) <= documented, sorted(set(RESULT_COLUMNS) - documented)
