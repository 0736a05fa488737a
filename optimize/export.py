"""Best designs exported as design files that `gainbench simulate` and `certify` accept."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import tomli_w

from .spec import Campaign, FamilySearch
from .store import StoredEvaluation


def write_design(path: Path, campaign: Campaign, search: FamilySearch, theta: np.ndarray,
                 best: StoredEvaluation | None, certified: bool, note: str = "") -> None:
    """Write a family's best design as a design file (replacing the file in one step).

    The file holds the campaign's robot, trajectory and scenario tables and the family's gains at
    ``theta``, under a header that names the campaign and the commands that read it.

    Parameters
    ----------
    path : pathlib.Path
        The design file to write.
    campaign : Campaign
        The campaign the design comes from.
    search : FamilySearch
        The family searched.
    theta : numpy.ndarray
        The family's parameters of the best design.
    best : StoredEvaluation or None
        The stored evaluation of that design (its id and objective go into the description);
        None for a design the search did not evaluate (the baseline kept, ``note`` says why).
    certified : bool
        Whether Theorem 1 certifies it, for the description.
    note : str
        The description's first words when ``best`` is None.
    """
    data = {
        "name": f"{campaign.name}_{search.name}",
        "description": (f"best {search.name} design of campaign {campaign.name} (evaluation {best.eval_id}, "
                        f"objective {best.record.objective:.6g}, certified {certified})" if best is not None else
                        f"{note} (campaign {campaign.name}, certified {certified})"),
        **{key: value for key, value in campaign.study.tables.items()},
        "controller": {"family": search.name, "gains": search.family.as_dict(theta)},
    }
    header = (f"# Exported by gainbench from campaign {campaign.name} (config {campaign.config_hash[:12]}).\n"
              f"# Simulate: gainbench simulate {path.name}    Certify: gainbench certify {path.name}\n"
              f"# On the robot: gainbench export {path.name} --out {path.stem}_c  (C99, manifest, ros2_control)\n")
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(header + tomli_w.dumps(data))
    tmp.replace(path)

__all__ = ["write_design"]
