"""Output files (issue 27): every command writes only inside what it was asked, whole, never
through a symlink, never over a file unasked, whatever the names in its inputs."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

import lhlink.cli.analyze as analyze_cli
from lhlink.analysis.folders import analyze_folder
from lhlink.analysis.tum_export import tum_files
from lhlink.estimate import registry
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.scene import SCENES, standing
from lhlink.mock.server import MockServer
from lhlink.protocol import output, system_config, usdlog
from lhlink.protocol.errors import OutputError
from lhlink.protocol.usdlog import EventType, Field, LogWriter
from support import SCENE_CONFIG, big_log, run

SYSTEM = system_config.load(SCENE_CONFIG)


def snapshot(folder: Path) -> dict:
    """Every entry under ``folder``, nothing followed: a symlink by its target, a file by its
    bytes, a folder as such."""
    entries = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            path = Path(root) / name
            key = str(path.relative_to(folder))
            if path.is_symlink():
                entries[key] = ("link", os.readlink(path))
            elif path.is_dir():
                entries[key] = ("folder",)
            else:
                entries[key] = ("file", path.read_bytes())
    return entries


@pytest.fixture
def outside(tmp_path) -> Path:
    """A folder no command is asked to write into, holding a file someone cares about."""
    folder = tmp_path / "outside"
    folder.mkdir()
    (folder / "victim").write_bytes(b"mine")
    return folder


def plant(folder: Path, names, outside: Path) -> None:
    """A symlink at each of ``names`` in ``folder``: every other one to the victim, the rest
    dangling into ``outside`` (a write through them would create a file there)."""
    for k, name in enumerate(sorted(names)):
        link = folder / name
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(outside / "victim" if k % 2 else outside / f"new-{k}")


@pytest.fixture
def recorded(swept_folder) -> Path:
    """An analysable folder without the dataset (conftest's simulated sweep); read only."""
    return swept_folder[1]


@pytest.fixture
def mock(tmp_path, monkeypatch):
    """The mock, holding a closed log of 6 kB to download."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with MockServer(port=0, card=tmp_path / "card") as server:
        server.cf.usd.last_closed = big_log(6000)
        yield server


# the one helper


def test_write_refuses_an_existing_file_and_replaces_it_only_with_force(tmp_path):
    path = tmp_path / "a" / "f.txt"
    output.write(path, "one")
    with pytest.raises(OutputError, match="f.txt exists; pass --force"):
        output.write(path, "two")
    assert path.read_text() == "one"
    output.write(path, b"two", force=True)
    assert path.read_text() == "two" and os.listdir(path.parent) == ["f.txt"]  # no temporary left


@pytest.mark.parametrize("force", [False, True])
def test_a_symlink_is_never_written_through(tmp_path, outside, force):
    plant(tmp_path, ["dangling", "live"], outside)  # dangling -> outside/new-0, live -> victim
    before = snapshot(tmp_path)
    for name in ("dangling", "live"):
        with pytest.raises(OutputError, match=f"{name} is a symlink; not writing through it"):
            output.write(tmp_path / name, "theirs", force)
        with pytest.raises(OutputError, match="is a symlink"):
            output.create(tmp_path / name)
    with pytest.raises(OutputError, match="is a symlink"):
        output.reopen(tmp_path / "live")
    assert snapshot(tmp_path) == before


def test_a_file_that_appears_before_the_rename_is_kept(tmp_path, outside, monkeypatch):
    """Without force the finished file is placed by link(2), which fails when anything came
    meanwhile; with force, rename(2) replaces a link that came after the check as a link."""
    tmp, path = tmp_path / ".tmp", tmp_path / "f"
    tmp.write_text("ours")
    path.write_text("theirs")  # came after the check
    with pytest.raises(OutputError, match="exists"):
        output.place(tmp, path)
    assert path.read_text() == "theirs" and tmp.read_text() == "ours"
    path.unlink()
    path.symlink_to(outside / "victim")
    monkeypatch.setattr(output, "check", lambda p, force=False: Path(p))  # the link came just after
    output.place(tmp, path, force=True)
    assert not path.is_symlink() and path.read_text() == "ours"
    assert (outside / "victim").read_bytes() == b"mine"


@given(st.lists(st.text(min_size=0, max_size=300), unique=True, max_size=8))
def test_safe_names_are_plain_and_distinct_and_keep_plain_names(names):
    stems = output.safe_names(names)
    assert set(stems) == set(names)
    assert all(output.is_safe_name(s) for s in stems.values())
    assert len({s.casefold() for s in stems.values()}) == len(names)  # distinct, even on macOS
    plain = [n for n in names if output.is_safe_name(n)]
    if len({n.casefold() for n in plain}) == len(plain):
        assert all(stems[n] == n for n in plain)


# issue 27's reproductions, one per break


def test_decode_csv_names_from_the_log_stay_in_the_folder(tmp_path, outside, capsys):
    """(1) Event names are the log's: ``../../escape_rel`` and an absolute path made files
    outside DIR, and --force overwrote them."""
    (tmp_path / "out").mkdir()
    csv = tmp_path / "out" / "csv"
    names = ["../../escape_rel", f"{outside}/escape_abs", "a/b", "a_b", "lhAngle", "LHANGLE", ".."]
    types = [EventType(i, name, (Field("v", "f"),)) for i, name in enumerate(names)]
    writer = LogWriter(2, types)
    for i, name in enumerate(names):
        writer.add(name, 1000, [float(i)])
    log = tmp_path / "log00"
    log.write_bytes(writer.finish())
    (tmp_path / "escape_rel.csv").write_bytes(b"mine")  # where ../../ from DIR pointed
    (outside / "escape_abs.csv").write_bytes(b"mine")
    around = {"top": snapshot(tmp_path / "outside"), "tmp": sorted(os.listdir(tmp_path))}
    for force in ([], ["--force"]):
        code, _, err = run(capsys, "decode", log, "--csv", csv, *force)
        assert code == 0, err
        assert {"top": snapshot(tmp_path / "outside"), "tmp": sorted(os.listdir(tmp_path))} == around
    files = sorted(os.listdir(csv))
    assert len(files) == len(names) and all(output.is_safe_name(f) for f in files)
    assert "a_b.csv" in files and "lhAngle.csv" in files  # plain names stay as they are
    values = sorted(float(p.read_text().splitlines()[1].split(",")[-1]) for p in csv.iterdir())
    assert values == [float(i) for i in range(len(names))]  # one file per event, none shared
    assert (tmp_path / "escape_rel.csv").read_bytes() == b"mine"


@pytest.mark.parametrize("flags", [[], ["--force"], ["--resume"]])
def test_download_never_writes_through_planted_part_files(mock, tmp_path, outside, capsys, flags):
    """(2) ``download -o F`` opened F.part and wrote F.part.json through symlinks placed there."""
    out = tmp_path / "out"
    plant(out, ["log00.part", "log00.part.json"], outside)
    before = snapshot(out), snapshot(outside)
    code, _, err = run(capsys, "download", mock.uri, "-o", out / "log00", *flags)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "log00.part is a symlink; not writing through it" in err
    assert (snapshot(out), snapshot(outside)) == before


def test_download_names_a_broken_download_left_in_the_way(mock, tmp_path, capsys):
    out = tmp_path / "log00"
    part = tmp_path / "log00.part"
    part.write_bytes(b"earlier")
    code, _, err = run(capsys, "download", mock.uri, "-o", out)
    assert code == 2 and "left by a broken download: pass --resume" in err
    assert part.read_bytes() == b"earlier" and not out.exists()
    code, _, err = run(capsys, "download", mock.uri, "-o", out, "--force")  # starts over
    assert code == 0, err
    assert out.read_bytes() == mock.cf.usd.last_closed and not part.exists()


@pytest.mark.parametrize("force", [[], ["--force"]])
def test_analyze_plots_refuse_a_dangling_symlink(recorded, tmp_path, outside, capsys, force):
    """(3) ``analyze --plots DIR`` wrote through a dangling symlink in DIR."""
    plots = tmp_path / "plots"
    plant(plots, ["accuracy_boxplot.png"], outside)  # dangling, into outside
    before = snapshot(tmp_path)
    code, _, err = run(capsys, "analyze", recorded, "--plots", plots, *force)
    assert code == 2 and err.strip().splitlines()[-1] == (
        f"lhlink analyze: {plots / 'accuracy_boxplot.png'} is a symlink; not writing through it "
        "(remove it or choose another name)")
    assert snapshot(tmp_path) == before  # not even the aligned track: refused before drawing


def test_the_mock_card_keeps_its_logs_on_the_card(tmp_path):
    """(4) A config.txt file-name stem of ``../../x`` made logs outside the card; a dangling
    symlink named as the next log was written through."""
    card = tmp_path / "a" / "card"
    card.mkdir(parents=True)
    config = (SCENES / "config.txt").read_text().splitlines()
    stem_line = next(i for i, line in enumerate(config) if "file name" in line)
    config[stem_line] = "../../x   # file name"
    (card / "config.txt").write_text("\n".join(config) + "\n")
    before = snapshot(tmp_path)
    cf = SimCrazyflie(standing(SYSTEM, [0, 0, 0]), card)
    cf.usd.set_logging(1, cf.cf_us(cf.t))
    assert not cf.usd.can_log and not cf.usd.logging
    console = b"".join(p.data for p in cf.outbox).decode()
    assert "file name '../../x' is not a plain file name" in console
    assert snapshot(tmp_path) == before
    config[stem_line] = "log   # file name"
    (card / "config.txt").write_text("\n".join(config) + "\n")
    (card / "log00").symlink_to(tmp_path / "escaped")
    cf.usd.mount()
    cf.usd.set_logging(1, cf.cf_us(cf.t))
    cf.advance(cf.t + 0.2)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    assert cf.usd.last_name == "log01" and usdlog.load(card / "log01").crc_ok
    assert not (tmp_path / "escaped").exists() and (card / "log00").is_symlink()


def test_a_json_that_appears_while_analysing_is_not_replaced(recorded, tmp_path, outside,
                                                              capsys, monkeypatch):
    """(5) --json was checked at the start and written at the end with force."""
    target = tmp_path / "results.json"
    real = analyze_cli.analyze_folders
    appears = {"what": "file"}

    def meanwhile(*args, **kwargs):
        result = real(*args, **kwargs)
        if appears["what"] == "file":
            target.write_text("theirs")  # another run, or the user
        else:
            target.symlink_to(outside / "victim")
        return result

    monkeypatch.setattr(analyze_cli, "analyze_folders", meanwhile)
    code, _, err = run(capsys, "analyze", recorded, "--json", target)
    assert code == 2 and err.strip().splitlines()[-1] == (
        f"lhlink analyze: {target} exists; pass --force to overwrite it")
    assert target.read_text() == "theirs"
    target.unlink()
    appears["what"] = "link"
    code, _, err = run(capsys, "analyze", recorded, "--json", target, "--force")
    assert code == 2 and f"{target} is a symlink" in err
    assert target.is_symlink() and (outside / "victim").read_bytes() == b"mine"


# every writing command, in a folder prepared with symlinks


def test_no_command_writes_through_a_symlink_or_outside_its_folder(recorded, mock, tmp_path,
                                                                  outside, capsys):
    out = tmp_path / "out"
    log = recorded / "log00"
    folder = recorded.name
    events = usdlog.load(log).event_types
    tums = [f.name for f in tum_files([analyze_folder(recorded)], registry.ONBOARD)]
    commands = {  # the files each writes, and how it is run
        "decode": ([f"csv/{e.name}.csv" for e in events] + ["log.npz"],
                   ["decode", log, "--csv", out / "csv", "--npz", out / "log.npz"]),
        "analyze --json": (["results.json"], ["analyze", recorded, "--json", out / "results.json"]),
        "analyze --plots": ([f"plots/{n}.png" for n in ("accuracy_boxplot", f"{folder}_log00_aligned")],
                            ["analyze", recorded, "--plots", out / "plots"]),
        "analyze --export-tum": ([f"tum/{name}" for name in tums],
                                 ["analyze", recorded, "--export-tum", out / "tum"]),
        "analyze --report": (["report.html"], ["analyze", recorded, "--report", out / "report.html"]),
        "replay": (["replayed.npz"], ["replay", log, "--config", SCENE_CONFIG, "--out",
                                      out / "replayed.npz"]),
        "download": (["log00", "log00.part", "log00.part.json"],
                     ["download", mock.uri, "-o", out / "log00"]),
        "geometry": (["geometry.yaml"], ["geometry", "download", mock.uri, "-o",
                                         out / "geometry.yaml"]),
        "config": (["config.txt"], ["config", "write", out / "config.txt"]),
    }
    for name, (files, argv) in commands.items():
        plant(out, files, outside)
        before = snapshot(out), snapshot(outside)
        for force in ([], ["--force"]):
            code, _, err = run(capsys, *argv, *force)
            assert code == 2 and "is a symlink; not writing through it" in err, (name, err)
            assert (snapshot(out), snapshot(outside)) == before, name
        for path in files:
            (out / path).unlink()
    # the names free, a stray dangling symlink beside each: every command writes regular files
    # at the names asked, and nothing else anywhere
    for sub in ("", "csv", "plots", "tum"):
        (out / sub / "stray").symlink_to(outside / f"stray-{sub}")
    before = snapshot(out), snapshot(outside)
    for name, (files, argv) in commands.items():
        code, _, err = run(capsys, *argv)
        assert code == 0, (name, err)
    after = snapshot(out)
    written = {k for k in after if k not in before[0]}
    expected = {f for files, _ in commands.values() for f in files} - {"log00.part",
                                                                        "log00.part.json"}
    assert written == expected and all(after[k][0] == "file" for k in written)
    assert {k: v for k, v in after.items() if k in before[0]} == before[0]
    assert snapshot(outside) == before[1]
    assert json.loads((out / "results.json").read_text())["folders"][folder]
