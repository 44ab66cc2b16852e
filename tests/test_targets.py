"""Scripted target motion: minimum-jerk moves, steps, and queries that fold from the last ended move."""

import numpy as np

from vsdemo.targets import Move, TargetScript, min_jerk

START = (1.0, 0.0, 0.9)


def test_a_move_follows_minimum_jerk_and_ends_exactly_on_its_goal():
    script = TargetScript(START, [Move(1.0, (1.0, 0.4, 0.9), 2.0), Move(5.0, (1.2, 0.4, 1.0), 0.0)])
    np.testing.assert_array_equal(script.position(0.5), START)
    np.testing.assert_allclose(script.position(2.0), [1.0, 0.4 * min_jerk(0.5), 0.9], atol=1e-15)
    assert min_jerk(0.5) == 0.5
    np.testing.assert_array_equal(script.position(3.0), [1.0, 0.4, 0.9])
    np.testing.assert_array_equal(script.position(4.99), [1.0, 0.4, 0.9])
    np.testing.assert_array_equal(script.position(5.0), [1.2, 0.4, 1.0])  # a step


def test_queries_in_any_order_equal_a_fold_over_every_move():
    """The script remembers the last move that has ended; whatever the order of the queries, each
    answer is the one a fresh script (folding every move from the start) gives, to the bit."""
    rng = np.random.default_rng(3)
    moves = [Move(0.5 + 1.5 * k, tuple(rng.uniform(-1, 1, 3)), float(rng.choice([0.0, 0.7, 4.0])))
             for k in range(60)]  # long moves overlap the next ones
    script = TargetScript(START, moves)
    for t in np.arange(0.0, 95.0, 0.05):  # tick by tick, as the loop asks
        np.testing.assert_array_equal(script.position(t), TargetScript(START, moves).position(t))
    assert script._ended > 50  # it folds from a late move: the queries stay cheap
    for t in (40.0, 3.3, 91.0, 91.0, 12.345):  # back and forth in time
        np.testing.assert_array_equal(script.position(t), TargetScript(START, moves).position(t))


def test_the_answer_is_a_copy():
    script = TargetScript(START, [Move(0.0, (2.0, 2.0, 2.0), 0.0)])
    script.position(1.0)[:] = 0.0
    np.testing.assert_array_equal(script.position(1.0), [2.0, 2.0, 2.0])
