"""Bad config files end with one line naming the file, the key and the allowed range, exit code 2."""
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]


def make_scenario(tmp_path: Path, scenario_edit=None, controller_edit=None, vehicle_edit=None) -> Path:
    for sub in ("vehicles", "controllers", "scenarios"):
        (tmp_path / sub).mkdir()
    vehicle = yaml.safe_load((ROOT / "configs/vehicles/x500.yaml").read_text())
    ctrl = yaml.safe_load((ROOT / "configs/controllers/paper_smc.yaml").read_text())
    sc = yaml.safe_load((ROOT / "configs/scenarios/paper_spiral.yaml").read_text())
    for data, edit in ((vehicle, vehicle_edit), (ctrl, controller_edit), (sc, scenario_edit)):
        if edit:
            edit(data)
    (tmp_path / "vehicles/x500.yaml").write_text(yaml.safe_dump(vehicle))
    (tmp_path / "controllers/paper_smc.yaml").write_text(yaml.safe_dump(ctrl))
    path = tmp_path / "scenarios/s.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def run_sim(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "offboard", "sim", str(path), "--controller", "smc"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


def set_in(d, dotted, value):
    keys = dotted.split(".")
    for k in keys[:-1]:
        d = d.setdefault(k, {})
    d[keys[-1]] = value


CASES = [
    # (which file, edit, file name in message, key in message, words that must appear)
    ("scenario", lambda d: set_in(d, "duration", 30), "s.yaml", "duration", "unknown key"),
    ("vehicle", lambda d: d.update(mass_g=2064), "x500.yaml", "mass_g", "unknown key"),
    ("vehicle", lambda d: d.update(mass_kg="2064 g"), "x500.yaml", "mass_kg", "kg"),
    ("controller", lambda d: d["k_switch"].__setitem__(0, -1.0), "paper_smc.yaml", "k_switch[0]", "[0, 1000]"),
    ("controller", lambda d: d["lambda_per_s"].__setitem__(4, 0.0), "paper_smc.yaml", "lambda_per_s[4]",
     "(0, 100] 1/s"),
    ("controller", lambda d: d.update(lambda_per_s=[1.0, 1.0, 1.0]), "paper_smc.yaml", "lambda_per_s",
     "list of 6"),
    ("scenario", lambda d: d.update(dt_s=0.0), "s.yaml", "dt_s", "(0, 0.1] s"),
    ("scenario", lambda d: d.update(dt_s=-0.01), "s.yaml", "dt_s", "(0, 0.1] s"),
    ("scenario", lambda d: set_in(d, "trajectory.omega_rad_s", 3.0), "s.yaml", "trajectory.omega_rad_s",
     "allowed |omega| <="),
    ("scenario", lambda d: set_in(d, "output", "thrust"), "s.yaml", "output", "torque, attitude"),
    ("controller", lambda d: set_in(d, "observer.gain_per_s", [20, 20, 20, 20, 20, "fast"]), "paper_smc.yaml",
     "observer.gain_per_s[5]", "1/s"),
]


@pytest.mark.parametrize("which,edit,fname,key,words", CASES)
def test_bad_config_is_one_line_exit_2(tmp_path, which, edit, fname, key, words):
    kwargs = {f"{which}_edit": edit}
    path = make_scenario(tmp_path, **kwargs)
    p = run_sim(path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr
    line = lines[0]
    assert fname in line and f": {key}:" in line and words in line, line


def test_missing_and_malformed_files(tmp_path):
    p = run_sim(tmp_path / "nope.yaml")
    assert p.returncode == 2 and "nope.yaml: cannot read file" in p.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("vehicle: [unclosed\n")
    p = run_sim(bad)
    assert p.returncode == 2 and "bad.yaml: line" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_check_config_accepts_the_shipped_files():
    files = [str(p) for p in sorted((ROOT / "configs").glob("*/*.yaml"))]
    p = subprocess.run([sys.executable, "-m", "offboard", "check-config", *files], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    assert p.returncode == 0, p.stderr


def test_docs_config_reference_lists_every_key():
    """The config reference (docs/config.md) is generated from the schemas; it must not fall behind them."""
    from offboard.commands.check_config import REFERENCE
    from offboard.config import describe
    readme = (ROOT / "docs" / "config.md").read_text()
    missing = [f"{kind}: {key}" for kind, cls in REFERENCE.items() for key, *_ in describe(cls)
               if f"`{key}`" not in readme]
    assert not missing, f"regenerate with `offboard check-config --reference`: {missing[:10]}"


@pytest.mark.parametrize("names,words", [(["ATTITUDE", "NOT_A_MESSAGE"], "'NOT_A_MESSAGE' is not a MAVLink message"),
                                         (["attitude", "local_position_ned"],
                                          "LOCAL_POSITION_NED is read by the flight")])
def test_mission_streams_off_names_real_unread_streams(tmp_path, names, words):
    mission = yaml.safe_load((ROOT / "configs/missions/spiral.yaml").read_text())
    for key in ("vehicle", "controller"):
        mission[key] = str((ROOT / "configs/missions" / mission[key]).resolve())
    mission["streams_off"] = names
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(mission))
    p = subprocess.run([sys.executable, "-m", "offboard", "check-config", "--kind", "mission", str(path)],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "m.yaml: streams_off: " in lines[0] and words in lines[0], \
        p.stderr


def test_the_airframe_leaves_exactly_the_simulated_vehicles_keys_to_it():
    """offboard.settings.VehicleSettings.SIMULATION_KEYS names what mock_autopilot.settings.SimVehicleSettings adds."""
    from dataclasses import fields

    from mock_autopilot.settings import SimVehicleSettings
    from offboard.settings import VehicleSettings
    added = [f.name for f in fields(SimVehicleSettings) if f.name not in {g.name for g in fields(VehicleSettings)}]
    assert added == list(VehicleSettings.SIMULATION_KEYS)


def test_a_mission_reads_the_airframe_and_check_config_also_the_simulated_keys(tmp_path):
    from offboard.config import ConfigError
    from offboard.settings import VehicleSettings, load_mission
    vehicle = yaml.safe_load((ROOT / "configs/vehicles/x500.yaml").read_text())
    vehicle["inner_loop"] = {"attitude_p": [6.5, 6.5]}               # the mock's key, wrong
    (tmp_path / "v.yaml").write_text(yaml.safe_dump(vehicle))
    mission = yaml.safe_load((ROOT / "configs/missions/spiral.yaml").read_text())
    mission["vehicle"] = str(tmp_path / "v.yaml")
    mission["controller"] = str((ROOT / "configs/missions" / mission["controller"]).resolve())
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(mission))
    m = load_mission(path)                                           # the flight needs the airframe only
    assert type(m.vehicle) is VehicleSettings and m.vehicle.mass_kg == vehicle["mass_kg"]
    p = subprocess.run([sys.executable, "-m", "offboard", "check-config", "--kind", "mission", str(path)],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "v.yaml: inner_loop.attitude_p: expected a list of 3 values" in lines[0], lines[0]
    vehicle["mass_g"] = vehicle.pop("mass_kg")                        # a typo the flight must still refuse
    (tmp_path / "v.yaml").write_text(yaml.safe_dump(vehicle))
    with pytest.raises(ConfigError, match=r"v.yaml: mass_g: unknown key \(did you mean 'mass_kg'\?"):
        load_mission(path)
