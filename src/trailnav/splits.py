"""Training, validation and test worlds: three disjoint ranges of world seeds.

A world is generated from one integer seed (``trailnav.sim.world.generate_world``). Which split a world belongs
to is a property of its seed, not a convention kept by whoever picks the numbers:

    train   0               <= seed < 10,000,000,000   (what ``sim dataset`` draws by default: uint32 seeds)
    val     10,000,000,000  <= seed < 20,000,000,000
    test    20,000,000,000  <= seed < 30,000,000,000

so a test world can never be drawn for training data, whatever seed or index a user passes. Seeds at or above
30,000,000,000 belong to no split and are refused. ``world_seed(split, k)`` is world number k of a split
(k >= 0); ``split_of(seed)`` reads the split back from any seed, so every dataset, evaluation and flight can
record and check it.

The protocol (models/trailnet.md): candidates are trained on train worlds and chosen on val worlds only; the
test worlds, the long trail and the real photos are looked at once per released model.
"""

from __future__ import annotations

from .errors import BadInputError

SPLITS = ("train", "val", "test")
SPAN = 10_000_000_000  # seeds per split: more than a uint32, so a SeedSequence-drawn offset always fits
BASES = {name: i * SPAN for i, name in enumerate(SPLITS)}
END = len(SPLITS) * SPAN


def check_split(split: str, name: str = "--split") -> str:
    if split not in SPLITS:
        raise BadInputError(f"{name} must be one of {', '.join(SPLITS)}, got {split!r}")
    return split


def world_seed(split: str, index: int) -> int:
    """World number ``index`` (0, 1, ...) of ``split``."""
    check_split(split, "split")
    if isinstance(index, bool) or int(index) != index or not 0 <= int(index) < SPAN:
        raise BadInputError(f"a world index must be an integer in [0, {SPAN}), got {index!r}")
    return BASES[split] + int(index)


def split_of(seed: int) -> str:
    """The split a world seed belongs to (a one-line error for a seed outside every split)."""
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise BadInputError(f"a world seed must be a non-negative integer, got {seed!r}")
    if seed >= END:
        raise BadInputError(f"world seed {seed} belongs to no split (train, val and test seeds are below {END:,})")
    return SPLITS[int(seed) // SPAN]


def index_in_split(seed: int) -> int:
    """The seed's number within its split (``world_seed(split_of(s), index_in_split(s)) == s``)."""
    split_of(seed)
    return int(seed) % SPAN


def describe(seed: int) -> dict:
    """What a report records about a world: its seed, split and number within the split."""
    return {"seed": int(seed), "split": split_of(seed), "split_index": index_in_split(seed)}


def require_split(seeds, allowed: tuple[str, ...], what: str) -> None:
    """A one-line error when any of ``seeds`` lies outside ``allowed`` (e.g. training data from test worlds)."""
    bad = sorted({split_of(s) for s in seeds} - set(allowed))
    if bad:
        offending = [int(s) for s in seeds if split_of(s) in bad][:3]
        raise BadInputError(f"{what} holds {' and '.join(bad)} worlds (seeds {', '.join(map(str, offending))}"
                            f"{', ...' if len(offending) == 3 else ''}); only {' / '.join(allowed)} worlds may be "
                            f"used here (trailnav.splits)")
