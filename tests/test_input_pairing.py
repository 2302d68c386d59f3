"""The planner node's input pairing without ROS: lockstep waits for each odometry's own inputs (or
its wait), in order; latest plans only the newest odometry and counts the ones it drops."""

from active_planner.input_pairing import PlannerInputs
from personality_estimator.pairing import StampedStore


def test_a_store_answers_the_latest_value_at_or_before_a_stamp_and_keeps_the_last_few() -> None:
    store: StampedStore[str] = StampedStore(keep=2)
    assert store.at_or_before(1.0) is None and store.newest() is None
    for stamp, value in ((0.0, "a"), (0.25, "b"), (0.5, "c")):
        store.add(stamp, value)
    assert len(store) == 2 and 0.0 not in store                    # the oldest dropped
    assert store.at_or_before(0.4) == "b" and store.at_or_before(0.5) == "c" and store.at_or_before(0.1) is None
    assert store.newest() == "c" and store.later_than(0.25) and not store.later_than(0.5)


def test_lockstep_plans_each_odometry_in_order_once_its_own_tracks_and_beliefs_are_there() -> None:
    inputs = PlannerInputs(live=False)
    inputs.add_odometry(0.0, "odom0", arrived_s=10.0)
    inputs.add_odometry(0.25, "odom1", arrived_s=10.1)
    inputs.tracks.add(0.0, "tracks0")
    assert inputs.next_ready(None, wait_s=0.5).odometry == "odom0"   # no beliefs yet: nothing to wait for
    inputs.beliefs.add(0.0, {7: None})
    inputs.tracks.add(0.25, "tracks1")
    assert inputs.next_ready(None, wait_s=0.5) is None               # beliefs of 0.25 not there yet
    assert inputs.next_ready(10.5, wait_s=0.5) is None               # its wait is not over
    late = inputs.next_ready(10.7, wait_s=0.5)                        # it is: planned on the latest, flagged
    assert (late.stamp_s, late.complete) == (0.25, False)
    assert inputs.for_stamp(0.25) == ("tracks1", {7: None})
    assert inputs.next_ready(11.0, wait_s=0.5) is None and inputs.dropped_odometries == 0


def test_lockstep_waiting_for_the_grid_plans_no_odometry_before_it_came() -> None:
    """A slow estimator's grid must not leave the first steps planned on the constant-velocity crowd."""
    inputs = PlannerInputs(live=False, wait_for_grid=True)
    inputs.add_odometry(0.0, "odom0", arrived_s=10.0)
    inputs.tracks.add(0.0, "tracks0")
    assert inputs.next_ready(None, wait_s=0.5) is None               # tracks there, the grid not yet
    assert inputs.next_ready(10.2, wait_s=0.5) is None
    inputs.have_grid = True
    ready = inputs.next_ready(None, wait_s=0.5)
    assert (ready.odometry, ready.complete) == ("odom0", True)
    inputs = PlannerInputs(live=False, wait_for_grid=True)
    inputs.add_odometry(0.0, "odom0", arrived_s=10.0)
    inputs.tracks.add(0.0, "tracks0")
    late = inputs.next_ready(10.6, wait_s=0.5)                        # no grid within the wait: flagged late
    assert (late.odometry, late.complete) == ("odom0", False)


def test_latest_keeps_only_the_newest_odometry_and_counts_the_dropped_ones() -> None:
    inputs = PlannerInputs(live=True)
    for k in range(4):
        inputs.add_odometry(k * 0.05, f"odom{k}", arrived_s=float(k))
        inputs.tracks.add(k * 0.05, f"tracks{k}")
    newest = inputs.take_newest()
    assert newest.odometry == "odom3" and inputs.dropped_odometries == 3
    assert inputs.take_newest() is None
    assert inputs.for_stamp(0.0) == ("tracks3", None)                # the newest, whatever the stamp
