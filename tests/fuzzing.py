"""What the property tests share: their example counts and the strategy of
any plain value a TOML document (or a careless caller) may hold.

``make test`` runs each property with its bounded default; ``make fuzz``
sets DELAYTRACK_FUZZ_EXAMPLES to run each for minutes.
"""

from __future__ import annotations

import os

from hypothesis import strategies as st


def examples(default: int) -> int:
    """The example count: DELAYTRACK_FUZZ_EXAMPLES when set (and not 0), else ``default``."""
    return int(os.environ.get("DELAYTRACK_FUZZ_EXAMPLES") or 0) or default


plain = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=12,
)
"""Any plain value: None, booleans, integers past 64 bits, floats with NaN
and infinities, short text, and lists and tables of them."""
