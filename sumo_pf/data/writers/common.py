"""What the writers share."""
from __future__ import annotations

import numpy as np
import pandas as pd


def nearest_followers(lead: np.ndarray, frame: np.ndarray, out_id: np.ndarray, gap: np.ndarray,
                      has: np.ndarray, key: pd.MultiIndex) -> np.ndarray:
    """Per row of ``key`` (vehicle, frame): the output id (``out_id``) of the closest vehicle
    following it at that frame - among the rows ``has`` whose leader it is, the one with the
    smallest ``gap`` (ties by row order) - or 0 without one. Both layouts store this
    "Following" column beside their "Preceding" one."""
    fol = np.zeros(len(key), dtype=np.int64)
    if has.any():
        f = pd.DataFrame({"lead": lead[has], "frame": frame[has], "id": out_id[has],
                          "gap": gap[has]}).sort_values(["lead", "frame", "gap"], kind="stable")
        f = f.drop_duplicates(["lead", "frame"])
        fol = pd.Series(f["id"].to_numpy(), index=pd.MultiIndex.from_arrays(
            [f["lead"].to_numpy(), f["frame"].to_numpy()])).reindex(key).fillna(0).to_numpy().astype(np.int64)
    return fol
