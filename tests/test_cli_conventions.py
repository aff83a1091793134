"""The CLI convention (docs/cli-conventions.md) holds: its table is read and every subcommand's
parser (biped.cli.main.build_parser) is walked against it and against the rules every command
shares; the checker is shown to catch a violation of each rule; the behaviour behind the names
(--json, the mechanism from the gait file, the old spellings, the progress line) is run."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pytest

from biped.cli._common import Deprecated
from biped.cli.main import HELP_WIDTH, SUBCOMMANDS, build_parser, main
from biped.robots.generate import MECHANISMS

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "cli-conventions.md"
COLUMNS = ("command", "reads", "writes", "mechanism", "seed", "json", "progress", "old")
NONE = "—"
FILE_DESTS = ("gait", "run", "gaits", "runs")  # the options that name a file or folder read
GAIT_LIKE = re.compile(r"gait|warm|seed-|start-from", re.I)


def read_table(text: str) -> dict[str, dict[str, str]]:
    """command -> {column: cell} of the convention table (the one whose header starts ``| command |``)."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| command |"))
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        assert len(cells) == len(COLUMNS), line
        row = dict(zip(COLUMNS, cells))
        rows[row["command"].strip("`")] = row
    return rows


def options(cell: str) -> list[str]:
    """The option names a cell lists (``--gait FILE``, ``--html`` ...)."""
    return re.findall(r"`(-{1,2}[\w-]+)", cell)


def commands(ap: argparse.ArgumentParser) -> dict[str, tuple[argparse.ArgumentParser, str | None]]:
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in sub._choices_actions}
    return {name: (p, helps.get(name)) for name, p in sub.choices.items()}


def violations(ap: argparse.ArgumentParser, table: dict[str, dict[str, str]]) -> list[str]:
    """Every way the parser breaks the convention or disagrees with the table (empty: it holds)."""
    out: list[str] = []
    subs = commands(ap)
    if set(subs) != set(table):
        out.append(f"commands in the parser {sorted(subs)} != in the table {sorted(table)}")
    for name, (p, help_) in subs.items():
        row = table.get(name)
        if row is None:
            continue
        bad = out.append
        if not help_ or "\n" in help_ or len(help_) > HELP_WIDTH:
            bad(f"{name}: its help must be one line of at most {HELP_WIDTH} characters: {help_!r}")
        acts = {s: a for a in p._actions for s in a.option_strings}
        visible = [a for a in p._actions if a.option_strings and a.help is not argparse.SUPPRESS]
        old = [a for a in p._actions if isinstance(a, Deprecated)]
        takes_value = [a for a in visible if a.nargs != 0]
        # reads: the file options are the table's, and every gait option is --gait
        reads = options(row["reads"])
        for opt in reads:
            if opt not in acts or isinstance(acts[opt], Deprecated):
                bad(f"{name}: the table says it reads {opt}, the parser has no such option")
        for a in takes_value:
            first = next((s for s in a.option_strings if s.startswith("--")), a.option_strings[0])
            if a.dest in FILE_DESTS and a.type in (None, str) and first not in reads:  # not a count (baseline --runs N)
                bad(f"{name}: {first} reads a file the table does not list")
            text = " ".join(a.option_strings) + f" {a.metavar or ''} {a.dest}"
            if GAIT_LIKE.search(text) and first not in ("--gait", "--gaits", "--seed") and first not in reads:
                bad(f"{name}: {first} looks like a gait input: a gait file read is --gait")
        # writes: --out wherever the table lists it, and only there
        writes = options(row["writes"])
        for opt in writes:
            if opt not in acts:
                bad(f"{name}: the table says it writes {opt}, the parser has no such option")
        if any(a.dest == "out" for a in visible) and "--out" not in writes:
            bad(f"{name}: has --out, the table lists no --out")
        if writes and "--out" not in writes and name != "show":
            bad(f"{name}: writes a file without --out")
        # -m/--mechanism: one option, one spelling, the same choices everywhere
        m, cell = acts.get("--mechanism") or acts.get("-m"), row["mechanism"]
        if cell == NONE:
            if m is not None:
                bad(f"{name}: has -m/--mechanism, the table says none")
        elif m is None:
            bad(f"{name}: no -m/--mechanism, the table says {cell!r}")
        else:
            if m.option_strings != ["--mechanism", "-m"] or tuple(m.choices or ()) != tuple(MECHANISMS):
                bad(f"{name}: -m/--mechanism must be spelled --mechanism, -m with the choices {MECHANISMS}")
            if ("gait's" in cell or "run's" in cell) and m.default is not None:
                bad(f"{name}: -m defaults to {m.default!r}, the table says it is the file's")
            if cell == "default kneed" and m.default != "kneed":
                bad(f"{name}: -m defaults to {m.default!r}, the table says kneed")
            if cell == "one or more" and m.nargs != "+":
                bad(f"{name}: -m takes one value, the table says one or more")
        # --seed: an int seed of a random generator, nothing else
        for a in p._actions:
            if "--seed" in a.option_strings and not isinstance(a, Deprecated) and a.type is not int:
                bad(f"{name}: --seed must be an int (a random seed), takes {a.metavar or a.type}")
        seed = acts.get("--seed")
        has_seed = seed is not None and not isinstance(seed, Deprecated)
        if has_seed != (row["seed"] != NONE):
            bad(f"{name}: --seed in the parser: {has_seed}, in the table: {row['seed']!r}")
        # --json, --quiet/--progress as the table says
        j = acts.get("--json")
        if (j is not None and j.nargs == 0) != (row["json"] == "yes"):
            bad(f"{name}: --json in the parser: {j is not None}, in the table: {row['json']!r}")
        progress = "--quiet" in acts and "--progress" in acts
        if progress != (row["progress"] != NONE):
            bad(f"{name}: --quiet/--progress in the parser: {progress}, in the table: {row['progress']!r}")
        # old spellings: hidden, the table's, each storing into a visible option's place
        olds = {s for a in old for s in a.option_strings}
        if olds != set(options(row["old"])):
            bad(f"{name}: deprecated spellings {sorted(olds)}, the table lists {options(row['old'])}")
        for a in old:
            if a.help is not argparse.SUPPRESS or not any(v.dest == a.dest for v in visible):
                bad(f"{name}: {a.option_strings[0]} must be hidden and stand for a visible option")
    return out


@pytest.fixture(scope="module")
def table():
    return read_table(DOC.read_text())


def test_the_table_lists_every_command_and_every_parser_holds_it(table):
    assert list(table) == list(SUBCOMMANDS)
    assert violations(build_parser(), table) == []


def _sub(ap, name):
    return commands(ap)[name][0]


@pytest.mark.parametrize("break_it, expect", [
    (lambda ap, t: _sub(ap, "optimize").add_argument("--start-gait", metavar="FILE"), "--start-gait looks like"),
    (lambda ap, t: _sub(ap, "track").add_argument("--warm-start", metavar="GAIT"), "--warm-start looks like"),
    (lambda ap, t: _sub(ap, "study").add_argument("--seed", metavar="FILE"), "--seed must be an int"),
    (lambda ap, t: _sub(ap, "info").add_argument("--out"), "has --out, the table lists no --out"),
    (lambda ap, t: _sub(ap, "urdf").add_argument("--mechanism", choices=("kneed",)), "urdf: has -m/--mechanism"),
    (lambda ap, t: t["track"].update(mechanism="default kneed"), "track: -m defaults to None"),
    (lambda ap, t: t["figures"].update(progress="steps"), "figures: --quiet/--progress"),
    (lambda ap, t: t["study"].update(old=NONE), "study: deprecated spellings"),
    (lambda ap, t: t["report"].update(json=NONE), "report: --json"),
    (lambda ap, t: t.pop("info"), "commands in the parser"),
    (lambda ap, t: commands(ap)["info"][0].add_argument("--run", metavar="FILE"), "info: --run reads a file"),
])
def test_the_checker_finds_each_kind_of_violation(table, break_it, expect):
    """The walk can fail: a parser or a table broken in one place is caught, by the right rule."""
    ap = build_parser()
    t = {k: dict(v) for k, v in table.items()}
    break_it(ap, t)
    found = violations(ap, t)
    assert any(expect in v for v in found), found


def test_a_long_or_missing_help_is_a_violation(table):
    ap = build_parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    next(a for a in sub._choices_actions if a.dest == "show").help = "x" * (HELP_WIDTH + 1)
    assert any("show: its help must be one line" in v for v in violations(ap, table))


def test_the_top_level_help_lists_every_command_on_one_line_and_version(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        line = next(x for x in out.splitlines() if x.strip().startswith(name + " "))
        assert len(line.split(maxsplit=1)) == 2, line  # the name and its help on one line
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.startswith("biped ")


# ---- what the names do ------------------------------------------------------------------------

@pytest.mark.parametrize("argv, dest, value, line", [
    (["optimize", "--warm-start", "g.json"], "gait", "g.json", "--warm-start is now --gait"),
    (["baseline", "--seed", "g.json"], "gait", "g.json", "--seed is now --gait"),
    (["study", "--seed-gait", "cold", "--out", "d"], "gait", "cold", "--seed-gait is now --gait"),
    (["show", "--gait", "g.json"], "run", "g.json", "--gait is now --run"),
    (["figures", "--gait", "g.json", "--out", "d"], "run", "g.json", "--gait is now --run"),
    (["report", "--mechanisms", "kneed", "semi_compass", "--out", "d"], "mechanism", ["kneed", "semi_compass"],
     "--mechanisms is now --mechanism/-m"),
])
def test_an_old_spelling_still_works_and_says_the_new_one(argv, dest, value, line, capsys):
    args = build_parser().parse_args(argv)
    assert getattr(args, dest) == value
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and line in err and "the old name still works" in err


def test_report_takes_m_once_or_repeated():
    assert build_parser().parse_args(["report", "-m", "kneed", "-m", "semi_compass", "--out", "d"]).mechanism == \
        ["kneed", "semi_compass"]
    assert build_parser().parse_args(["report", "--out", "d"]).mechanism is None  # all four


@pytest.mark.parametrize("command", ["simulate", "track", "stability"])
def test_a_mechanism_that_is_not_the_gait_files_is_one_line_and_exit_2(command, capsys, tmp_path):
    argv = [command, "-m", "kneed", "--gait", str(ROOT / "gaits" / "semi_compass.json"), "--out", str(tmp_path / "x")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--mechanism kneed but" in err and "a semi_compass gait" in err
    assert not (tmp_path / "x").exists()


def test_json_is_one_object_on_stdout_and_the_text_goes_to_stderr(capfd):
    assert main(["info", "-m", "springy_shin", "--json"]) == 0
    out, err = capfd.readouterr()
    doc = json.loads(out)
    assert doc["command"] == "info" and doc["exit_code"] == 0 and doc["mechanism"] == "springy_shin"
    assert doc["springs"][0]["joint"] and "mechanism springy_shin:" in err


def test_json_of_an_error_has_its_line(capfd, tmp_path):
    assert main(["simulate", "-m", "kneed", "--gait", str(ROOT / "gaits" / "semi_compass.json"),
                 "--out", str(tmp_path / "x.json"), "--json"]) == 2
    out, err = capfd.readouterr()
    doc = json.loads(out)
    assert doc["exit_code"] == 2 and doc["error"].startswith("error: --mechanism kneed but")
    assert "biped: error:" in err


def test_track_takes_the_mechanism_from_the_gait_prints_progress_and_json(capfd, tmp_path, monkeypatch):
    """No -m: the gait's mechanism names the default output; --progress forces the progress line
    on stderr (not a terminal here) beside --json; stdout is the JSON alone."""
    monkeypatch.chdir(tmp_path)
    gait = ROOT / "gaits" / "semi_compass.json"
    assert main(["track", "--gait", str(gait), "--steps", "1", "--json", "--progress"]) == 0
    out, err = capfd.readouterr()
    doc = json.loads(out)
    assert doc["mechanism"] == "semi_compass" and doc["summary"]["steps_completed"] == 1
    assert Path(doc["out"]) == Path("runs/semi_compass_track.json") and (tmp_path / doc["out"]).is_file()
    assert "[progress] track semi_compass: 1/1 steps (100 %)" in err and "ETA 0:00" in err
    assert "step 1 done" in err  # the human text, on stderr under --json
    # --quiet: neither the progress line nor the running log; the summary stays
    assert main(["track", "--gait", str(gait), "--steps", "1", "--quiet", "--progress", "--out", "q.json"]) == 0
    out, err = capfd.readouterr()
    assert "[progress]" not in out + err and "step 1 done" not in out and "wrote q.json" in out


def test_without_a_terminal_the_progress_line_is_off_unless_asked(capfd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("BIPED_PROGRESS", raising=False)
    gait = str(ROOT / "gaits" / "semi_compass.json")
    assert main(["simulate", "--gait", gait, "--steps", "2", "--out", "s.json"]) == 0
    assert "[progress]" not in capfd.readouterr().err
    monkeypatch.setenv("BIPED_PROGRESS", "1")
    assert main(["simulate", "--gait", gait, "--steps", "2", "--out", "s.json"]) == 0
    # the first update is always printed; later ones at most once a second (a fast machine may
    # replay the second step within that second, so "1/2" is not asserted)
    assert "[progress] simulate semi_compass: 0/2 steps (0 %)" in capfd.readouterr().err
