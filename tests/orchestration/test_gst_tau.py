"""τ fitted as a kept share of iteration 1's silver perplexities (GSTConfig.tau_keep)."""

import numpy as np
import pytest

from ela.orchestration.gst.iteration import fitted_tau
from ela.workers.gst.roles import PerplexityFilter


@pytest.mark.parametrize("keep", [0.1, 0.32, 0.5, 0.9, 1.0])
def test_fitted_tau_keeps_the_asked_share_through_the_filter(keep):
    ppl = np.random.default_rng(0).lognormal(1.5, 0.6, 1000).tolist()
    tau = fitted_tau(ppl, keep)
    dialogs = [
        {"image_id": 0, "caption": "c", "rounds": [{"question": "q", "answer": "a", "ppl": p} for p in ppl]}
    ]
    flt = PerplexityFilter(tau)
    flt.apply(dialogs)
    assert flt.stats["kept"] == int(np.ceil(keep * len(ppl)))


def test_fitted_tau_needs_silver():
    with pytest.raises(ValueError, match="tau_keep=0.3: iteration 1 made no silver answers"):
        fitted_tau([], 0.3)
