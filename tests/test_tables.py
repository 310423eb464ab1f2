"""The results tables of README.md and docs/results.md come from the shipped result files."""

from __future__ import annotations

from pathlib import Path

import pytest

from bearingrl.cli import main
from bearingrl.evaluation.tables import SuiteFiles, readme_table, replace_block, scenario_tables, update

ROOT = Path(__file__).resolve().parent.parent

STEMS = (
    "tracking_error_burn_in_m",
    "near_collision_step_fraction",
    "episodes_with_near_collision",
    "return_eq10",
    "tracking_error_burn_in_median_m",
    "lost_track",
)
HEADER = ",".join(
    [
        "scenario",
        "policy",
        "episodes",
        "status",
        *(f"{s}{x}" for s in STEMS for x in ("", "_ci_low", "_ci_high")),
        "note",
    ]
)
SUMMARY = f"""{HEADER}
v2_default,greedy,10,ok,3.5,3,4,0.01,0.005,0.02,0.1,0.05,0.2,270,269,271,2.5,2.2,2.8,0.01,0,0.05,
v2_default,orbit:r=22,10,ok,3.1,2.8,3.4,0.008,0.004,0.016,0.12,0.06,0.2,271,270,272,2.3,2.1,2.5,0,0,0.03,
"""
PAIRED = """scenario,policy,metric,reference,n,value,ci_low,ci_high,p,p_holm,marker
v2_default,orbit:r=22,d_mean_error,greedy,10,-0.4,-0.7,-0.1,0.004,0.02,better
v2_default,orbit:r=22,d_lost_track,greedy,10,-0.01,-0.03,0.01,0.3,0.6,
v2_default,(minimum detectable),d_mean_error,greedy,2,0.33,,,,0.41,
"""


@pytest.fixture
def suite_folder(tmp_path):
    folder = tmp_path / "suite"
    folder.mkdir()
    (folder / "summary.csv").write_text(SUMMARY)
    (folder / "paired_summary.csv").write_text(PAIRED)
    return folder


def test_the_readme_table_shows_the_corrected_marker_the_median_and_the_detectable_difference(suite_folder):
    text = readme_table(SuiteFiles.read(suite_folder))
    assert "| `greedy` | 3.50 [3.00, 4.00]; median 2.50 |" in text
    assert "| `orbit:r=22` *(privileged)* | **3.10 [2.80, 3.40] (better)**; median 2.30 |" in text
    assert "| detectable Δ (80 % power) | 0.33 m |" in text and "| episodes | 10 |" in text


def test_the_scenario_tables_list_every_metric_and_mark_only_corrected_differences(suite_folder):
    text = scenario_tables(SuiteFiles.read(suite_folder), "v2_default")
    assert "| `orbit:r=22` *(privileged)* | 3.10 [2.80, 3.40] | 2.30 [2.10, 2.50] | 0.0 [0.0, 3.0] |" in text
    assert "**-0.40 [-0.70, -0.10], p = 0.02 better**" in text
    assert "-1.0 [-3.0, +1.0], p = 0.6 |" in text  # lost track: no marker


def test_update_rewrites_blocks_and_check_reports_drift(suite_folder, tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("intro\n<!-- tables:s:greedy:begin -->\nstale\n<!-- tables:s:greedy:end -->\nafter\n")
    assert update([doc], {"s": suite_folder}, check=True) == [doc]
    assert "stale" in doc.read_text()  # check writes nothing
    assert update([doc], {"s": suite_folder}) == [doc]
    assert "stale" not in doc.read_text() and doc.read_text().endswith("after\n")
    assert update([doc], {"s": suite_folder}, check=True) == []
    with pytest.raises(ValueError, match="no block 'x'"):
        replace_block("no markers", "x", "")


@pytest.mark.parametrize(
    ("block", "words"),
    [
        ("s:greedy,gredy", ["['gredy'] are in no world", "'orbit:r=22'"]),  # a misspelt row: once dashes
        ("s/v2_nowhere", ["no world 'v2_nowhere'", "v2_default"]),
        ("s@nogroup", ["no seed group 'nogroup'"]),
    ],
)
def test_a_block_naming_what_its_source_lacks_is_one_error_and_no_document_changes(
    suite_folder, tmp_path, block, words
):
    good = tmp_path / "good.md"
    good.write_text("<!-- tables:s:greedy:begin -->\nstale\n<!-- tables:s:greedy:end -->\n")
    bad = tmp_path / "bad.md"
    bad.write_text(f"<!-- tables:{block}:begin -->\n<!-- tables:{block}:end -->\n")
    with pytest.raises(ValueError) as err:
        update([good, bad], {"s": suite_folder})
    assert str(bad) in str(err.value) and all(w in str(err.value) for w in words), err.value
    assert "stale" in good.read_text()  # rendered first, so the good document was not written either


def test_a_result_file_without_a_column_is_named(suite_folder, tmp_path):
    lines = (suite_folder / "summary.csv").read_text().splitlines()
    header = lines[0].split(",")
    drop = header.index("episodes")
    (suite_folder / "summary.csv").write_text(
        "\n".join(",".join(c for i, c in enumerate(line.split(",")) if i != drop) for line in lines) + "\n"
    )
    doc = tmp_path / "doc.md"
    doc.write_text("<!-- tables:s:greedy:begin -->\n<!-- tables:s:greedy:end -->\n")
    with pytest.raises(ValueError, match=r"summary\.csv: no column episodes"):
        update([doc], {"s": suite_folder})


def test_shipped_docs_match_their_result_files(capsys):
    # README.md and docs/results.md hold generated blocks; regenerate them and compare.
    assert main(["tables", "--root", str(ROOT), "--check"]) == 0, capsys.readouterr().out


def test_tables_names_a_missing_source_folder(tmp_path, capsys):
    assert main(["tables", "--root", str(tmp_path), "--source", "x=nowhere"]) == 2
    assert "--source" in capsys.readouterr().err


def test_the_readme_stays_within_700_words_besides_its_generated_tables():
    import re

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    prose = re.sub(r"<!-- tables:(.*?):begin -->.*?<!-- tables:\1:end -->", "", text, flags=re.S)
    assert "<!-- tables:" not in prose  # every block was found and removed
    assert len(prose.split()) <= 700, len(prose.split())


@pytest.mark.parametrize(
    "document, old, new",
    [
        ("README.md", "24.3 % [20.7, 27.8]", "34.3 % [20.7, 27.8]"),
        ("bearingrl/data/policies/zoo.yaml", "0.7 ms", "0.2 ms"),
        (
            "docs/experiments/2026-12-22-results-discrete-sac-in-the-bearing-worlds-chosen-on.md",
            "seed 1 **−1.76 m**",
            "seed 1 **−2.76 m**",
        ),
    ],
)
def test_a_hand_typed_figure_changed_fails_the_check(tmp_path, capsys, document, old, new):
    """Every number outside the generated blocks of README.md, docs and the zoo cards is locked
    (docs/figures.lock): changing one fails `bearingrl tables --check`, naming its paragraph."""
    import shutil

    from bearingrl.evaluation.figures_lock import LOCK_FILE, locked_documents

    for doc in {*locked_documents(ROOT), LOCK_FILE, "docs/evaluation.md"}:
        (tmp_path / doc).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / doc, tmp_path / doc)
    shutil.copytree(ROOT / "bearingrl" / "data" / "results", tmp_path / "bearingrl" / "data" / "results")
    shutil.copytree(ROOT / "bearingrl" / "data" / "ledger", tmp_path / "bearingrl" / "data" / "ledger")
    assert main(["tables", "--root", str(tmp_path), "--check"]) == 0, capsys.readouterr().out
    text = (tmp_path / document).read_text(encoding="utf-8")
    assert old in text, f"{old!r} is no longer in {document}: pick another figure for this test"
    (tmp_path / document).write_text(text.replace(old, new, 1), encoding="utf-8")
    assert main(["tables", "--root", str(tmp_path), "--check"]) == 1
    out = capsys.readouterr().out
    assert f"{document}: the figures of the paragraph starting" in out


def test_a_shipped_folder_is_a_source_by_its_name_without_a_list_to_edit(suite_folder, tmp_path, capsys):
    import shutil

    shutil.copytree(suite_folder, tmp_path / "repo" / "bearingrl" / "data" / "results" / "my-run")
    doc = tmp_path / "repo" / "doc.md"
    doc.write_text("<!-- tables:my-run:greedy:begin -->\n<!-- tables:my-run:greedy:end -->\n")
    assert main(["tables", "--root", str(tmp_path / "repo"), "--documents", "doc.md"]) == 0
    assert "| `greedy` | 3.50 [3.00, 4.00]; median 2.50 |" in doc.read_text()


def test_an_expert_iteration_folder_renders_each_runs_curve_from_its_rounds(tmp_path):
    from bearingrl.evaluation.tables import RoundsFiles, rounds_table

    folder = tmp_path / "exit"
    folder.mkdir()
    header = ("round,guided,search_error_m,val_greedy_m,val_net_delta_m,val_net_delta_low,val_net_delta_high,"
              "val_tree_delta_m,val_tree_delta_low,val_tree_delta_high,val_greedy_near_pct,val_net_near_pct,"
              "val_tree_near_pct")  # fmt: skip
    (folder / "rounds_a.csv").write_text(
        f"{header}\n1,False,14.3,15.39,2.93,-0.33,6.19,1.04,-1.63,3.72,1.57,1.5,0.593\n"
        "2,True,17.8,15.39,-1.25,-3.82,1.32,0.89,-2.03,3.82,1.57,0.937,0.71\n"
    )
    assert RoundsFiles.holds(folder) and not RoundsFiles.holds(tmp_path)
    lines = rounds_table(RoundsFiles.read(folder)).splitlines()
    assert (
        lines[2]
        == "| `a` | 1 | plain tree | 14.30 | 15.39 | +2.93 [-0.33, +6.19] | +1.04 [-1.63, +3.72] | 1.57 / 1.50 / 0.59 |"
    )
    assert lines[3].startswith("| `a` | 2 | tree + network | 17.80 | 15.39 | -1.25 [-3.82, +1.32]")
    doc = tmp_path / "page.md"
    doc.write_text("x\n<!-- tables:exit:begin -->\nold\n<!-- tables:exit:end -->\n")
    assert update([doc], {"exit": folder}) == [doc] and lines[2] in doc.read_text()
    (folder / "rounds_b.csv").write_text("round,guided\n1,False\n")  # a record without its columns is named
    with pytest.raises(ValueError, match="rounds_b.csv.*val_greedy_m"):
        RoundsFiles.read(folder)
