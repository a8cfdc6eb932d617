from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg

from vehicle.demo import main


def test_demo_writes_a_picture(tmp_path: Path) -> None:
    assert main(["--out", str(tmp_path), "--seed", "1"]) == 0
    img = mpimg.imread(tmp_path / "demo.png")
    assert img.shape[0] > 400 and img.shape[1] > 800 and img.std() > 0.05
