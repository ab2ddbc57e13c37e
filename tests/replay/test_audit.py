"""``seaspline.replay.audit``: a recording's step_commands.csv against its replay's
commands.csv, to 1e-9, with the first difference named."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seaspline.io.dive import write_columns
from seaspline.replay.audit import AUDIT_ATOL, audit_replay


def _columns(rng: np.random.Generator) -> dict[str, np.ndarray]:
    h = rng.uniform(0, 360, 50)
    h[3] = np.nan  # no command on that ping
    return {"t_s": np.arange(50) * 0.2, "heading_deg": h, "valid": np.isfinite(h).astype(float)}


def test_equal_columns_pass_and_the_first_difference_is_named(tmp_path: Path) -> None:
    cols = _columns(np.random.default_rng(1))
    write_columns(tmp_path / "rec.csv", cols)
    write_columns(tmp_path / "same.csv", {k: v.copy() for k, v in cols.items()})
    ok = audit_replay(tmp_path / "rec.csv", tmp_path / "same.csv")
    assert ok.equal and ok.rows == 50 and ok.max_abs_diff <= AUDIT_ATOL and "equals" in ok.line()
    off = {k: v.copy() for k, v in cols.items()}
    off["heading_deg"][17] += 1e-6
    off["heading_deg"][3] = 1.0  # NaN recorded, a value replayed
    write_columns(tmp_path / "off.csv", off)
    bad = audit_replay(tmp_path / "rec.csv", tmp_path / "off.csv")
    assert not bad.equal and bad.first_difference is not None
    assert bad.first_difference[:2] == (3, "heading_deg") and "row 4, heading_deg" in bad.line()
    fewer = {k: v[:-1] for k, v in cols.items()}
    write_columns(tmp_path / "short.csv", fewer)
    assert not audit_replay(tmp_path / "rec.csv", tmp_path / "short.csv").equal
