"""The rendezvous rule of the twin workers (twin.live.sharding), against its defining
properties rather than our own numbers: every car has one owner, shares are even,
a leaving worker moves only its own cars, a joining one takes only cars that it owns."""

import random

from twin.live.fleet_bench import fleet_estimate
from twin.live.sharding import assignment, owner_of

CARS = [f"multi/tower{t}/car{c}" for t in range(10) for c in range(100)]


def test_every_car_has_exactly_one_owner_among_the_live_workers():
    workers = [f"w{i}" for i in range(7)]
    share = assignment(CARS, workers)
    owned = [c for cars in share.values() for c in cars]
    assert sorted(owned) == sorted(CARS)
    assert owner_of("multi/a/b", []) is None


def test_the_rule_does_not_depend_on_the_order_the_workers_are_seen_in():
    workers = [f"w{i}" for i in range(5)]
    shuffled = random.Random(3).sample(workers, len(workers))
    assert all(owner_of(c, workers) == owner_of(c, shuffled) for c in CARS)


def test_shares_are_even_within_binomial_spread():
    n = 8
    share = assignment(CARS, [f"w{i}" for i in range(n)])
    mean = len(CARS) / n
    sigma = (len(CARS) * (1 / n) * (1 - 1 / n)) ** 0.5
    assert all(abs(len(cars) - mean) < 4 * sigma for cars in share.values()), \
        {w: len(c) for w, c in share.items()}


def test_a_leaving_worker_moves_only_its_cars_and_a_joining_one_takes_only_its_own():
    workers = [f"w{i}" for i in range(6)]
    before = {c: owner_of(c, workers) for c in CARS}
    left = {c: owner_of(c, workers[1:]) for c in CARS}
    moved = {c for c in CARS if before[c] != left[c]}
    assert moved == {c for c in CARS if before[c] == "w0"}
    joined = {c: owner_of(c, [*workers, "w6"]) for c in CARS}
    changed = {c for c in CARS if before[c] != joined[c]}
    assert changed and all(joined[c] == "w6" for c in changed)
    assert abs(len(changed) - len(CARS) / 7) < 4 * (len(CARS) / 7) ** 0.5


def test_the_fleet_estimate_counts_what_each_car_sends_through_the_router():
    # per car: 5 sensor streams and the twin's output at 100 batches/s and a health
    # message, each into the router and out of it once
    est = fleet_estimate(1000, cars_per_core=10.0, router_msgs_per_s=1e6,
                         router_cpu_us_per_msg=2.0)
    assert est["router_msgs_per_s"] == 1000 * 2 * 601
    assert est["router_capacity_msgs_per_s"] == 500_000  # one core at 2 us per message
    assert est["routers"] == 3 and est["worker_cores"] == 100
    assert est["cars_per_router"] == 415
    assert est["first_bottleneck"] == "the workers' CPU per car"


def test_a_fleet_of_car_frames_sends_a_car_s_sensors_as_one_message_a_block():
    # per car: 1 frame and the output at 100 batches/s and a health message, in and out
    est = fleet_estimate(1000, cars_per_core=10.0, router_msgs_per_s=1e6,
                         router_cpu_us_per_msg=2.0, recorder_cpu_us_per_msg=30.0,
                         layout="frames")
    assert est["router_msgs_per_s"] == 1000 * 2 * 201
    assert est["routers"] == 1 and est["cars_per_router"] == 1243
    assert est["recorder_cores"] == 6  # 200 000 batches/s at 30 us
    assert est["first_bottleneck"] == "the workers' CPU per car"  # 100 worker cores
    slow_recorder = fleet_estimate(1000, 100.0, 1e6, 2.0, 90.0, "frames")
    assert (slow_recorder["worker_cores"], slow_recorder["recorder_cores"]) == (10, 18)
    assert slow_recorder["first_bottleneck"] == "the recorders' CPU per message"
    with_view = fleet_estimate(1000, 100.0, 1e6, 2.0, 30.0, "frames",
                               view_cpu_ms_per_car_s=12.5)
    assert with_view["view_cores"] == 13 and with_view["first_bottleneck"] == \
        "the views' CPU per car"


def test_the_fleet_estimate_counts_the_recorders_of_every_batch():
    # 1000 cars' 5 sensor streams and output at 100 batches/s: 600 000 batches/s at 30 us
    # each is 18 cores
    est = fleet_estimate(1000, cars_per_core=10.0, router_msgs_per_s=1e6,
                         router_cpu_us_per_msg=2.0, recorder_cpu_us_per_msg=30.0)
    assert est["recorder_cores"] == 18
    assert fleet_estimate(1000, 10.0, 1e6, 2.0)["recorder_cores"] is None
