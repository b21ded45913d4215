"""The evaluation protocol's seed lists: development seeds for tuning, test seeds for reported numbers.

Every env id has the same split (``docs/protocol.md``). Tuning (gains, thresholds, test bounds chosen by
looking at outcomes) uses :data:`DEV_SEEDS` only; every figure quoted in the README, a note or the
leaderboard comes from :data:`TEST_SEEDS`, which no tuning has used. Episode ``i`` of an evaluation that
starts at seed ``s`` is ``reset(seed=s + i)``.
"""

from __future__ import annotations

#: Seeds used to tune policies and choose test bounds (episodes ``reset(seed=s)``, ``s`` in this range).
DEV_SEEDS = range(0, 100)

#: Seeds reserved for reported results; tests that assert success rates draw their blocks from here.
TEST_SEEDS = range(100, 1000)


def seed_block(first: int, count: int) -> range:
    """The ``count`` consecutive seeds from ``first``, checked to lie wholly in one list.

    Raises:
        ValueError: when the block is empty or straddles the development/test boundary.
    """
    if count < 1:
        raise ValueError(f"a seed block needs count >= 1, got {count}")
    block = range(first, first + count)
    for seeds in (DEV_SEEDS, TEST_SEEDS):
        if block[0] in seeds and block[-1] in seeds:
            return block
    raise ValueError(f"seeds {first}..{first + count - 1} are not wholly development seeds "
                     f"({DEV_SEEDS.start}..{DEV_SEEDS.stop - 1}) nor wholly test seeds "
                     f"({TEST_SEEDS.start}..{TEST_SEEDS.stop - 1})")


def test_seeds(count: int, offset: int = 0) -> range:
    """``count`` test seeds starting ``offset`` seeds into :data:`TEST_SEEDS`."""
    return seed_block(TEST_SEEDS.start + offset, count)


test_seeds.__test__ = False  # not a pytest test, despite its name
