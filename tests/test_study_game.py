"""The user study's pure parts: keys, the key-driven player, the game's rules, bots, sessions, statistics."""

from __future__ import annotations

import numpy as np
import pytest
from crowd_sim_node.simulation import SimConfig, Simulation
from crowd_study import study
from crowd_study.bot import Bot, bot_pens
from crowd_study.game import Game, GameConfig, GameError, schedule
from crowd_study.keys import ALL_STATES, KeyMessageError, KeyQuantiser, KeyState, key_velocity, parse_keys
from crowd_study.session import SessionError, parse_participant
from personality_estimator import personality
from personality_estimator.scenarios import make_scenario

SPEED = 2.2


# ---- keys -------------------------------------------------------------------------------

def test_keys_mean_map_frame_velocities_and_diagonals_are_not_faster() -> None:
    assert key_velocity(KeyState(up=True), SPEED) == pytest.approx([0.0, SPEED])
    assert key_velocity(KeyState(left=True), SPEED) == pytest.approx([-SPEED, 0.0])
    assert key_velocity(KeyState(up=True, right=True), SPEED) == pytest.approx([SPEED / np.sqrt(2)] * 2)
    assert key_velocity(KeyState(up=True, down=True), SPEED) == pytest.approx([0.0, 0.0])
    assert key_velocity(KeyState(), SPEED) == pytest.approx([0.0, 0.0])


@pytest.mark.parametrize("message, error", [
    ([1, 2], "expected an object"),
    ({"up": True, "jump": True}, "unknown key 'jump'"),
    ({"up": "yes"}, "up must be true or false"),
    ({"left": 1}, "left must be true or false"),
])
def test_a_malformed_key_message_is_refused_with_one_line(message: object, error: str) -> None:
    with pytest.raises(KeyMessageError, match=error) as info:
        parse_keys(message)
    assert "\n" not in str(info.value)


def test_parse_keys_reads_a_page_message() -> None:
    assert parse_keys({"up": True, "right": True}) == KeyState(up=True, right=True)
    assert parse_keys({}) == KeyState()


def test_the_quantiser_delivers_a_slow_velocity_on_average_by_tapping() -> None:
    quantiser = KeyQuantiser(SPEED)
    wanted = np.array([0.7, -0.4])
    delivered = [key_velocity(quantiser.press(wanted), SPEED) for _ in range(400)]
    assert np.mean(delivered, axis=0) == pytest.approx(wanted, abs=0.02)
    assert {tuple(v) for v in np.round(delivered, 6)} <= {tuple(np.round(key_velocity(k, SPEED), 6)) for k in ALL_STATES}
    assert np.any(np.linalg.norm(delivered, axis=1) == 0)   # it lets go between presses


# ---- the simulator's player ---------------------------------------------------------------

def test_the_player_moves_by_its_command_and_is_tracked_like_the_others() -> None:
    sim = Simulation(SimConfig(num_humans=6, seed=2, player=True, robot_range_m=60.0))
    i = sim.player_index
    assert i == 6 and sim.track_id(i) == 6 and len(sim.humans) == 6   # no ground truth for the player
    start = sim.positions[i].copy()
    direction = -np.sign(start)           # toward the room's centre, away from the walls
    for _ in range(8):
        sim.step(np.zeros(2), 0.0, direction * 1.0)
    assert sim.positions[i] - start == pytest.approx(direction * 8 * 0.25)
    assert i in sim.visible_humans()
    assert sim.goal_headings().shape == (8, 2)


def test_the_player_cannot_leave_the_room() -> None:
    sim = Simulation(SimConfig(num_humans=2, seed=0, player=True))
    for _ in range(200):
        sim.step(np.zeros(2), 0.0, np.array([2.5, 2.5]))
    assert sim.scenario.contains(sim.positions[sim.player_index][None], 0.29)[0]
    assert sim.velocities[sim.player_index] == pytest.approx([0.0, 0.0])   # pressed into the corner


def test_the_player_command_is_limited_and_must_be_finite() -> None:
    sim = Simulation(SimConfig(num_humans=1, seed=0, player=True, player_max_speed_mps=1.0))
    before = sim.positions[sim.player_index].copy()
    sim.step(np.zeros(2), 0.0, -np.sign(before) * 1e308)
    assert np.linalg.norm(sim.positions[sim.player_index] - before) == pytest.approx(0.25)
    with pytest.raises(Exception, match="player/cmd_vel: non-finite"):
        sim.step(np.zeros(2), 0.0, np.array([np.nan, 0.0]))


def test_the_crowd_avoids_the_player() -> None:
    """An ORCA walker heading straight at a standing player walks around it."""
    sim = Simulation(SimConfig(num_humans=1, seed=0, player=True, motion_model="orca"))
    sim.positions[:] = [[-5.0, 0.4], [0.0, 0.0], [15.0, 15.0]]   # a little off the line: ORCA keeps a head-on pair waiting
    sim.goals[:] = [[5.0, 0.4]]
    closest = np.inf
    for _ in range(60):
        sim.step(np.zeros(2), 0.0, np.zeros(2))
        closest = min(closest, float(np.linalg.norm(sim.positions[0] - sim.positions[1])))
    assert closest > 0.6                   # never touched
    assert sim.positions[0, 0] > 3.0       # and got past


def test_without_a_player_the_crowd_is_what_it_was() -> None:
    """Adding the player places it after the crowd: the crowd, the robot and their first steps are the same."""
    plain = Simulation(SimConfig(num_humans=5, seed=4))
    played = Simulation(SimConfig(num_humans=5, seed=4, player=True))
    assert played.positions[:5] == pytest.approx(plain.positions[:5])
    assert played.positions[-1] == pytest.approx(plain.positions[-1])
    assert plain.positions.shape == (6, 2) and plain.player_index is None


# ---- the game's rules ---------------------------------------------------------------------

def test_the_paper_s_durations_are_the_defaults() -> None:
    phases = schedule(GameConfig())
    assert [(p.name, p.start_s, p.end_s) for p in phases] == [("trial", 0, 160), ("part1", 160, 320), ("part2", 320, 370)]
    assert [p.name for p in schedule(GameConfig(part_order="II,I"))] == ["trial", "part2", "part1"]
    assert [p.name for p in schedule(GameConfig(trial_s=0, part2_s=0))] == ["part1"]


@pytest.mark.parametrize("change, error", [({"part1_s": -1.0}, "part1_s"), ({"part_order": "I"}, "part_order"),
                                           ({"trial_s": 0.0, "part1_s": 0.0, "part2_s": 0.0}, "at least one phase"),
                                           ({"player_speed_mps": 0.0}, "player_speed_mps")])
def test_bad_game_parameters_are_named(change: dict, error: str) -> None:
    with pytest.raises(GameError, match=error):
        GameConfig(**change).validate()


def test_targets_reward_and_collisions_count_once_per_contact() -> None:
    config = GameConfig(trial_s=0, part1_s=10, part2_s=5, target_min_distance_m=5.0)
    game = Game(config, make_scenario("room"))
    ids, far = np.array([0, 1]), np.array([[10.0, 10.0], [-10.0, -10.0]])
    robot = np.array([15.0, -15.0])
    game.update(0.0, np.zeros(2), ids, far, robot)
    target = game.target.copy()
    assert np.linalg.norm(target) >= 5.0
    game.update(0.25, target, ids, far, robot)          # reached
    assert game.tallies["part1"].targets == 1 and not np.allclose(game.target, target)
    touching = np.array([[0.5, 0.0], [-10.0, -10.0]])
    for t in (0.5, 0.75, 1.0):                            # one contact over three steps: one collision
        game.update(t, np.zeros(2), ids, touching, robot)
    game.update(1.25, np.zeros(2), ids, far, np.array([0.0, 0.4]))   # the robot counts too
    assert game.tallies["part1"].collisions == 2
    assert game.state()["score"] == 100 - 2 * 30
    game.update(10.0, np.zeros(2), ids, far, robot)      # part II: no target, one highlighted agent
    assert game.phase().name == "part2" and game.target is None and game.highlighted in (0, 1)
    game.update(15.0, np.zeros(2), ids, far, robot)
    assert game.finished and game.state()["phase"] == "finished"
    summary = game.summary()
    assert [p["targets"] for p in summary["phases"]] == [1, 0] and summary["highlighted"] in (0, 1)


# ---- bots ---------------------------------------------------------------------------------

def _walk(pen: np.ndarray, seconds: float) -> tuple[Game, float, float]:
    sim = Simulation(SimConfig(num_humans=10, seed=3, player=True))
    config = GameConfig(trial_s=0, part1_s=seconds, part2_s=0)
    game = Game(config, sim.scenario)
    bot = Bot(pen, config.player_speed_mps, sim.scenario, 0.25)
    i, n = sim.player_index, sim.num_humans
    nearest = []
    while not game.finished:
        game.update(sim.time_s, sim.positions[i], np.arange(n), sim.positions[:n], sim.positions[-1])
        others, others_v = np.delete(sim.positions, i, axis=0), np.delete(sim.velocities, i, axis=0)
        keys = bot.keys(sim.positions[i], sim.velocities[i], game.target, None, others, others_v, np.full(n + 1, 0.3))
        sim.step(np.zeros(2), 0.0, key_velocity(keys, config.player_speed_mps))
        nearest.append(np.min(np.linalg.norm(sim.positions[:n] - sim.positions[i], axis=1)))
    speed = float(np.mean(np.linalg.norm(np.diff(sim.history[:, i], axis=0), axis=1))) / 0.25
    return game, speed, float(np.percentile(nearest, 5))


def test_a_bot_reaches_targets_and_its_personality_shows_in_its_walk() -> None:
    aggressive, fast, close = _walk(personality.category_pen("aggressive"), 60.0)
    shy, slow, apart = _walk(personality.category_pen("shy"), 60.0)
    assert aggressive.tallies["part1"].targets >= 2 and shy.tallies["part1"].targets >= 1
    assert fast > slow          # the aggressive bot's preferred speed is higher...
    assert close < apart        # ...and it keeps less personal space


def test_bot_pens_are_seeded_prior_draws() -> None:
    pens = bot_pens(12, 0)
    assert pens.shape == (12, 3) and np.array_equal(pens, bot_pens(12, 0)) and not np.array_equal(pens, bot_pens(12, 1))


# ---- the start page's participant -----------------------------------------------------------

def test_a_participant_entry_is_checked_field_by_field() -> None:
    p = parse_participant({"participant_id": "P07", "group": "A", "p": "0.5", "e": 1, "n": -0.25})
    assert p.self_report == (0.5, 1.0, -0.25) and p.group == "A"
    for form, error in [({"participant_id": "", "p": 0, "e": 0, "n": 0}, "participant_id"),
                        ({"participant_id": "a/b", "p": 0, "e": 0, "n": 0}, "participant_id"),
                        ({"participant_id": "x", "p": "high", "e": 0, "n": 0}, "p: the self-reported P"),
                        ({"participant_id": "x", "p": 0, "e": 0}, "n: the self-reported N"),
                        ({"participant_id": "x", "p": 0, "e": 99, "n": 0}, "must lie in"),
                        ({"participant_id": "x", "p": 0, "e": 0, "n": 0, "age": 3}, "unknown field 'age'")]:
        with pytest.raises(SessionError, match=error):
            parse_participant(form)


# ---- the statistics -------------------------------------------------------------------------

def _result(pid: str, group: str, reported: list[float], estimated: list[float]) -> study.SessionResult:
    from pathlib import Path
    return study.SessionResult(Path(pid), pid, group, np.array(reported), np.array(estimated), 1.0, 10,
                               {"targets": 1, "collisions": 0, "score": 100}, np.zeros(0), np.zeros(0))


def test_spearman_is_one_sided_and_the_classification_uses_both_splits() -> None:
    rng = np.random.default_rng(0)
    reported = rng.normal(size=(10, 3))
    good = [_result(f"p{i}", "", list(r), list(r * 0.5 + 0.01 * rng.normal(size=3))) for i, r in enumerate(reported)]
    rho = study.correlations(good)
    assert rho["overall"]["rho"] > 0.95 and rho["overall"]["p_one_sided"] < 1e-6 and rho["overall"]["n"] == 30
    reversed_ = [_result(f"p{i}", "", list(r), list(-r)) for i, r in enumerate(reported)]
    assert study.correlations(reversed_)["P"]["p_one_sided"] > 0.99    # H1 is rho > 0 only
    grid = personality.category_grid()
    exact = [_result(str(i), "", list(grid[i % 3]), list(grid[i % 3])) for i in range(6)]
    one_wrong = exact[:-1] + [_result("5", "", list(grid[2]), list(grid[0]))]
    c = study.classification(one_wrong, study.CATEGORIES, study.category)
    assert c["accuracy"] == pytest.approx(5 / 6)
    assert np.array(c["confusion"]).sum() == 6 and c["confusion"][2][0] == 1
    assert list(study.two_class(np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))) == ["aggressive", "shy"]


def test_mann_whitney_between_groups_and_its_errors() -> None:
    results = [_result(f"a{i}", "A", [0, 0, 0], [0.1 * i, 0, 0]) for i in range(5)] + \
              [_result(f"b{i}", "B", [0, 0, 0], [2 + 0.1 * i, 0, 0]) for i in range(5)]
    g = study.group_test(results, None, "length", "less")
    assert g["groups"] == ["A", "B"] and g["U"] == 0.0 and g["p"] < 0.01
    with pytest.raises(study.StudyError, match="no scored session of group 'C'"):
        study.group_test(results, ["A", "C"], "length", "two-sided")


def test_icc_of_ratings_and_its_one_line_errors(tmp_path) -> None:
    noise = np.random.default_rng(1).normal(0.0, 1.0, (6, 3))
    rows = ["clip,rater,rating"] + [f"{c},{r},{c * 10 + noise[c, r]}" for c in range(6) for r in range(3)]
    (tmp_path / "ratings.csv").write_text("\n".join(rows) + "\n")
    forms = {f["type"]: f for f in study.ratings_icc(tmp_path / "ratings.csv", "clip", "rater", "rating")}
    assert len(forms) == 6 and "ICC(1,1)" in forms
    assert all(f["ICC"] > 0.95 for f in forms.values())    # the raters nearly agree
    rows = ["clip,rater,rating"] + [f"{c},{r},{noise[c, r]}" for c in range(6) for r in range(3)]
    (tmp_path / "ratings.csv").write_text("\n".join(rows) + "\n")
    forms = {f["type"]: f for f in study.ratings_icc(tmp_path / "ratings.csv", "clip", "rater", "rating")}
    assert forms["ICC(1,1)"]["ICC"] < 0.5                  # noise alone: no agreement
    with pytest.raises(study.StudyError, match="no column 'score'"):
        study.ratings_icc(tmp_path / "ratings.csv", "clip", "rater", "score")
    with pytest.raises(study.StudyError, match="no such folder"):
        study.find_sessions(tmp_path / "nowhere")
    with pytest.raises(study.StudyError, match="no session"):
        study.find_sessions(tmp_path)


# ---- the web server (with the start page's lobby) -------------------------------------------

def test_the_lobby_serves_the_start_page_and_answers_bad_requests_with_one_line() -> None:
    import json
    import urllib.error
    import urllib.request

    from crowd_study.play import Lobby
    from crowd_study.web import WebServer

    lobby = Lobby()
    server = WebServer(lobby, 0)

    def post(path: str, body: bytes) -> tuple[int, dict]:
        request = urllib.request.Request(server.url + path.lstrip("/"), data=body, method="POST",
                                         headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=5) as reply:
                return reply.status, json.loads(reply.read())
        except urllib.error.HTTPError as err:
            return err.code, json.loads(err.read())

    try:
        assert server.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(server.url, timeout=5) as reply:
            assert b'id="participant_id"' in reply.read()
        with urllib.request.urlopen(server.url + "state", timeout=5) as reply:
            assert json.loads(reply.read()) == {"phase": "lobby"}
        assert post("/start", b"{not json")[0] == 400
        status, body = post("/start", json.dumps({"participant_id": "P1", "p": 0, "e": "x", "n": 0}).encode())
        assert status == 400 and body["error"].startswith("e: ") and "\n" not in body["error"]
        assert post("/keys", b'{"up": true}') == (400, {"error": "keys: no session is running yet"})
        assert post("/keys", b'{"up": 1}')[1]["error"] == "key message: up must be true or false, got 1"
        assert not lobby.entered.is_set()
        assert post("/start", json.dumps({"participant_id": "P1", "group": "A", "p": 0.1, "e": 0, "n": 0}).encode())[0] == 200
        assert lobby.entered.is_set() and lobby.participant.participant_id == "P1"
        assert post("/start", json.dumps({"participant_id": "P2", "p": 0, "e": 0, "n": 0}).encode())[0] == 400
    finally:
        server.close()


def test_comfort_mode_makes_the_player_the_planner_s_user(tmp_path) -> None:
    from crowd_study.play import session_sets

    participant = parse_participant({"participant_id": "007", "group": "", "p": 0, "e": 0, "n": 0})
    comfort = session_sets(participant, "comfort", 10, tmp_path / "session.yaml", 8080)
    assert "planner_node.mode=comfort" in comfort and "planner_node.user_track_id=10" in comfort
    assert "game_node.participant_id='007'" in comfort   # quoted: read as YAML, the id stays a string
    assert not any("user_track_id" in s for s in session_sets(participant, "active", 10, tmp_path / "s.yaml", 8080))
