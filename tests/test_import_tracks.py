"""Track files -> tracked_agents bags: each format round-trips (positions, ids, stamps, causal
velocities), confirmation delay, resampling, centring, one-line errors, and the real hotel scene
replays through the estimator to scored beliefs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from crowd_bags import bag
from crowd_bags.import_tracks import ImportOptions, convert, main
from crowd_bags.track_files import TrackImportError, detect_format, parse_columns

HOTEL_OBSMAT = Path("/work/shared/data/pedestrians/hotel_obsmat.txt")
# Two people, positions in 1/8 m and 0.25 s steps so that every expected value is exact in binary.
TRACKS = {
    7: [(0, 1.0, 2.0), (1, 1.5, 2.25), (2, 2.25, 2.5), (3, 3.0, 2.5)],
    42: [(1, -1.0, 0.0), (2, -1.0, 0.5), (3, -0.75, 1.25)],
}


def rows_of(tracks: dict[int, list[tuple[int, float, float]]], frames_per_step: int = 1) -> list[tuple[int, int, float, float]]:
    """(frame, id, x, y) rows in frame order."""
    return sorted((step * frames_per_step, key, x, y) for key, samples in tracks.items() for step, x, y in samples)


def read_bag(path: Path) -> list[tuple[int, int, list[tuple[int, float, float, float, float]]]]:
    """(log ns, stamp ns, [(id, x, y, vx, vy)]) of each tracked_agents message."""
    out = []
    for topic, log_ns, msg in bag.read_messages(path):
        assert topic == "tracked_agents" and msg.header.frame_id == "map"
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        out.append((log_ns, stamp, [(a.track_id, a.pose.pose.position.x, a.pose.pose.position.y,
                                     a.twist.twist.linear.x, a.twist.twist.linear.y) for a in msg.agents]))
    return out


def expected_messages(tracks, step_ns: int, start_ns: int = 0, confirm: int = 1, step_s: float = 0.25):
    """What an import of `tracks` at `step_ns` must give: backward-difference velocities, 0 at the first sample."""
    steps = sorted({s for samples in tracks.values() for s, _, _ in samples})
    out = {s: [] for s in steps}
    for key, samples in sorted(tracks.items()):
        for j, (s, x, y) in enumerate(samples):
            vx, vy = (0.0, 0.0) if j == 0 else ((x - samples[j - 1][1]) / step_s, (y - samples[j - 1][2]) / step_s)
            if j >= confirm - 1:
                out[s].append((key, x, y, vx, vy))
    return [(start_ns + s * step_ns, start_ns + s * step_ns, out[s]) for s in steps]


def run(tmp_path: Path, text: str, *args: str, name: str = "tracks.txt", out_name: str = "bag") -> tuple[int, Path]:
    """Import `text` (written to `name`) into the bag `out_name` with `args`; (exit code, bag path)."""
    source = tmp_path / name
    source.write_text(text)
    out = tmp_path / out_name
    return main([str(source), "--out", str(out), "--no-progress", *args]), out


def test_frames_file_round_trips_with_the_data_step_detected(tmp_path):
    # Frames 10 apart, taken as --data-step-s 0.25 s; tab separated like the benchmark files.
    text = "".join(f"{frame}\t{key}.0\t{x}\t{y}\n" for frame, key, x, y in rows_of(TRACKS, 10))
    code, out = run(tmp_path, text, "--data-step-s", "0.25", "--confirm-steps", "1", "--start-s", "100")
    assert code == 0
    assert read_bag(out) == expected_messages(TRACKS, 250_000_000, start_ns=100_000_000_000)


def test_default_step_is_0_4_s_per_detected_data_step(tmp_path):
    text = "".join(f"{frame} {key} {x} {y}\n" for frame, key, x, y in rows_of(TRACKS, 6))
    code, out = run(tmp_path, text, "--confirm-steps", "1")
    assert code == 0
    messages = read_bag(out)
    assert [stamp for _, stamp, _ in messages] == [k * 400_000_000 for k in range(4)]
    _, _, last = messages[-1]
    np.testing.assert_allclose(last[0][3:], [(3.0 - 2.25) / 0.4, 0.0], rtol=1e-12)


def test_obsmat_round_trips_with_y_in_the_fifth_column_and_its_velocities_on_request(tmp_path):
    # z and vz hold junk, the file's velocities are not the positions' differences: neither may leak.
    lines = [f"{frame} {key} {x} 9.0 {y} {10 * x} 9.0 {10 * y}\n" for frame, key, x, y in rows_of(TRACKS)]
    code, out = run(tmp_path, "".join(lines), "--fps", "4", "--confirm-steps", "1")
    assert code == 0 and read_bag(out) == expected_messages(TRACKS, 250_000_000)
    code, out = run(tmp_path, "".join(lines), "--fps", "4", "--confirm-steps", "1", "--velocities", "file",
                    out_name="file_velocities")
    assert code == 0
    with_file_velocities = [(log, stamp, [(k, x, y, 10 * x, 10 * y) for k, x, y, _, _ in agents])
                            for log, stamp, agents in expected_messages(TRACKS, 250_000_000)]
    assert read_bag(out) == with_file_velocities


def test_csv_with_named_columns_and_string_ids_round_trips(tmp_path):
    names = {7: "ped_b", 42: "ped_a"}
    text = "t;who;px;py;extra\n" + "".join(f"{frame * 0.25};{names[key]};{x};{y};0\n"
                                           for frame, key, x, y in rows_of(TRACKS))
    id_map = tmp_path / "ids.csv"
    code, out = run(tmp_path, text, "--time-column", "t", "--id-column", "who", "--x-column", "px",
                    "--y-column", "py", "--confirm-steps", "1", "--id-map", str(id_map), name="tracks.csv")
    assert code == 0
    renumbered = {7: 0, 42: 1}   # by first appearance: ped_b at t = 0
    expected = expected_messages({renumbered[k]: v for k, v in TRACKS.items()}, 250_000_000)
    assert read_bag(out) == expected
    assert id_map.read_text() == "file_id,track_id\nped_b,0\nped_a,1\n"


def test_csv_with_the_usual_names_is_detected_and_its_velocities_are_read(tmp_path):
    text = "frame,id,x,y,vx,vy\n" + "".join(f"{f},{k},{x},{y},0.5,-0.5\n" for f, k, x, y in rows_of(TRACKS))
    assert detect_format(text.splitlines()) == "csv"
    code, out = run(tmp_path, text, "--fps", "4", "--velocities", "file", "--confirm-steps", "1", name="t.csv")
    assert code == 0
    assert {(a[3], a[4]) for _, _, agents in read_bag(out) for a in agents} == {(0.5, -0.5)}


def test_formats_are_told_apart_by_their_columns():
    assert detect_format(["# comment", "", "0 1 2.0 3.0"]) == "frames"
    assert detect_format(["1 2 3 0 4 5 0 6"]) == "obsmat"
    with pytest.raises(TrackImportError, match="line 1: cannot tell the format from 5 numeric columns"):
        detect_format(["1 2 3 4 5"])


def test_a_track_is_published_from_its_confirmation_step_with_the_velocity_of_its_past(tmp_path):
    text = "".join(f"{frame} {key} {x} {y}\n" for frame, key, x, y in rows_of(TRACKS))
    code, out = run(tmp_path, text, "--fps", "4", "--confirm-steps", "3")
    assert code == 0
    messages = read_bag(out)
    assert messages == expected_messages(TRACKS, 250_000_000, confirm=3)
    assert [len(agents) for _, _, agents in messages] == [0, 0, 1, 2]   # the stamps go on while nobody is confirmed
    assert messages[2][2][0][3:] == ((2.25 - 1.5) / 0.25, (2.5 - 2.25) / 0.25)


def test_a_gap_splits_a_track_and_its_second_part_is_confirmed_anew():
    frames = np.array([0, 1, 2, 6, 7, 8], dtype=float)
    rows = parse_columns([f"{f:g} 5 {f:g} 0" for f in frames], "frames")
    scene = convert(rows, ImportOptions(frame_step_s=0.25, confirm_steps=2))
    assert scene.positions[:, 0].tolist() == [1, 2, 7, 8]
    assert scene.velocities[:, 0].tolist() == [4.0, 4.0, 4.0, 4.0]   # never across the gap
    assert scene.stamps_ns.tolist() == [f * 250_000_000 for f in frames]


def test_resampling_interpolates_positions_and_differences_them_at_the_new_step(tmp_path):
    # 0.5 s annotations resampled to 0.25 s: every other tick lies halfway between two annotations.
    track = {3: [(0, 0.0, 0.0), (1, 1.0, 0.5), (2, 1.5, 1.5)]}
    text = "".join(f"{frame} {key} {x} {y}\n" for frame, key, x, y in rows_of(track))
    code, out = run(tmp_path, text, "--frame-step-s", "0.5", "--step-s", "0.25", "--confirm-steps", "1")
    assert code == 0
    ticks = {3: [(0, 0.0, 0.0), (1, 0.5, 0.25), (2, 1.0, 0.5), (3, 1.25, 1.0), (4, 1.5, 1.5)]}
    assert read_bag(out) == expected_messages(ticks, 250_000_000)


def test_centring_subtracts_the_mean_position_and_keeps_the_velocities(tmp_path):
    text = "".join(f"{frame} {key} {x} {y}\n" for frame, key, x, y in rows_of(TRACKS))
    code, out = run(tmp_path, text, "--fps", "4", "--confirm-steps", "1", "--centre")
    assert code == 0
    mean = np.array([[x, y] for samples in TRACKS.values() for _, x, y in samples]).mean(axis=0)
    got = read_bag(out)
    positions = np.array([a[1:3] for _, _, agents in got for a in agents])
    np.testing.assert_allclose(positions.mean(axis=0), 0.0, atol=1e-12)
    for (_, _, agents), (_, _, expected) in zip(got, expected_messages(TRACKS, 250_000_000)):
        np.testing.assert_allclose([a[1:3] for a in agents], [np.subtract(e[1:3], mean) for e in expected], atol=1e-12)
        assert [a[3:] for a in agents] == [e[3:] for e in expected]


@pytest.mark.parametrize("text,args,message", [
    ("0 1 2.0 3.0\n1 1 2.5\n", [], "line 2: expected 4 columns (frame id x y), got 3"),
    ("0 1 2.0 3.0\n\n# c\n1 1 x 3.0\n", [], "line 4: not a number"),
    ("0 1 2.0 3.0\n1 1 nan 3.0\n", [], "line 2: NaN or inf"),
    ("0 1 2.0 3.0\n5 2 0 0\n0 1 2.5 3.0\n", [], "lines 1 and 3: track 1 twice at frame 0"),
    ("", [], "no track rows"),
    ("# only a comment\n", [], "no track rows"),
    ("frame,id,x,y\n", [], "no track rows below the header"),
    ("frame,id,x,y\n0,1,2\n", [], "line 2: expected 4 columns like the header, got 3"),
    ("frame,pid,x,y\n0,1,2,3\n", [], "no id column: the header has frame, pid, x, y; name it with --id-column"),
    ("frame,id,x,y\n0,1,2,3\n", ["--x-column", "east"], "unknown column 'east' (--x-column); the header has"),
    ("0 1 2.0 3.0\n", ["--velocities", "file"], "--velocities file: this file has no velocity columns"),
    ("0 1 2.0 3.0\n", [], "cannot detect the data's step"),
    ("0 1 2.0 3.0\n", ["--fps", "0"], "--fps must be a positive number"),
    ("time,id,x,y\n0,1,2,3\n", ["--fps", "10"], "the CSV's time column is in seconds"),
    ("0 1 2.0 3.0\n1 1 2.0 3.0\n", ["--confirm-steps", "0"], "--confirm-steps must be >= 1"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, text, args, message):
    code, out = run(tmp_path, text, *args)
    err = capsys.readouterr().err
    assert code == 2 and not out.exists()
    assert len(err.strip().splitlines()) == 1 and err.startswith("import_tracks: ")
    assert message in err, err


def test_an_existing_output_is_refused(tmp_path, capsys):
    (tmp_path / "bag").mkdir()
    code, _ = run(tmp_path, "0 1 2.0 3.0\n1 1 2.0 3.0\n")
    assert code == 2 and "exists already" in capsys.readouterr().err


# A hang guard only: a loaded host ran the hotel replay past 240 s (CI beside two closed loops).
MODULE_HANG_S = 1200


def module_run(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=MODULE_HANG_S,
                          env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.skipif(not HOTEL_OBSMAT.is_file(), reason="the recorded scenes are not on this machine")
def test_the_real_hotel_scene_imports_and_replays_to_scored_beliefs(tmp_path):
    pytest.importorskip("rclpy")
    imported = module_run("crowd_bags.import_tracks", str(HOTEL_OBSMAT), "--out", str(tmp_path / "tracks"),
                          "--no-progress")
    assert imported.returncode == 0, imported.stderr
    assert "390 people" in imported.stdout and "1168 messages every 0.4 s" in imported.stdout
    replayed = module_run("personality_estimator.replay", str(tmp_path / "tracks"), "--out", str(tmp_path / "beliefs"),
                          "--set", "scenario=open", "--no-progress")
    assert replayed.returncode == 0, replayed.stderr
    assert "without the robot" in replayed.stdout
    people = {b.track_id: b.num_updates for _, _, m in bag.read_messages(tmp_path / "beliefs", ["personality/beliefs"])
              for b in m.beliefs}
    assert sum(n > 0 for n in people.values()) > 300      # nearly every one of the 390 people, most several times
    assert sorted(people.values())[len(people) // 2] >= 10
