"""Issue 25's side-by-side (opt-in): the three scripts a user writes first with MAVSDK
(tests/external/mavsdk_scripts.py) flown on real PX4 v1.15.4 SIH, judged by SIH's ground truth
from its ULog, and on the bundled ``quadswarm sitl`` (px4 personality, px4_sih_quadx) at
--speed 1 and 5; each phase within 20 % or 0.3 m of the real one, times within 20 %, the path
within 0.5 m RMS, every flight landed and disarmed:

    python -m pytest tests/external/test_px4_side_by_side.py --px4-sih docs/scripts/px4_sih.sh \\
        --sitl-instance 7 -s
"""

import subprocess
import sys
import time

import pytest
from mavsdk_scripts import SCRIPTS, connect
from real_sitl import ROOT, _launch
from side_by_side import compare, newest_ulog, table, with_truth

SITL_PORT = 15747  # the bundled SITL's offboard port here (beside a real PX4 on 14540+N)


def _fly(url: str, script: str, speed: float = 1.0):
    m, system = connect(url, 90.0)
    try:
        return SCRIPTS[script](system, speed)
    finally:
        m.destroy()


def _bundled(script: str, speed: float, tmp_path):
    log = open(tmp_path / f"sitl_{speed:g}.log", "w", encoding="utf-8")
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "sitl", str(ROOT / "mission_configs/px4_sih_goal.yaml"),
                             "--speed", str(speed), "--port-base", str(SITL_PORT), "--gcs-port-base", "19570"],
                            stdout=log, stderr=subprocess.STDOUT)
    try:
        return _fly(f"udpin://127.0.0.1:{SITL_PORT}", script, speed)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        log.close()


@pytest.fixture
def real_px4(request, tmp_path, monkeypatch):
    """A fresh PX4 SIH whose working directory (and so its ULog) is under tmp_path."""
    path = request.config.getoption("--px4-sih")
    if not path:
        pytest.skip("no PX4 SIH given (--px4-sih PATH)")
    from pathlib import Path
    monkeypatch.setenv("PX4_RUN_ROOT", str(tmp_path / "px4-run"))  # docs/scripts/px4_sih.sh's working dirs
    instance = request.config.getoption("--sitl-instance")
    sitl = _launch(Path(path).expanduser().resolve(), instance, tmp_path, "px4")
    sitl.root = tmp_path / "px4-run" / str(instance) if not Path(path).is_dir() else tmp_path / "px4-rootfs"
    yield sitl
    sitl.stop()


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_the_bundled_sitl_flies_as_real_px4_sih(real_px4, script, tmp_path):
    url = real_px4.connection.replace("udpin:", "udpin://")
    real = _fly(url, script)
    time.sleep(1.0)  # the logger closes its file after the disarm
    truth = with_truth(real, newest_ulog(real_px4.root))
    real_px4.stop()  # one real-time flight at a time
    sims = {f"SITL x{s:g}": _bundled(script, s, tmp_path) for s in (1.0, 5.0)}
    rows, misses = compare(truth, sims)
    print(f"\n{script}\n" + table(rows, ["real (truth)", *sims]))
    print("real (estimate): " + ", ".join(f"{k} {v:.2f}" for k, v in real.figures.items()))
    assert not misses, misses
