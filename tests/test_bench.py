"""The speed benchmarks run end to end and print their ratios (smoke runs; the figures are in docs/bench.md)."""

import re

from sb3_aerr.bench import __main__ as dispatcher
from sb3_aerr.bench import learn, update
from tests.test_cli_errors import cli_error


def test_learn_vector_suite_prints_rates_and_a_ratio(capsys):
    learn.main(["--suites", "vector", "--chunk", "20", "--rounds", "2"])
    out = capsys.readouterr().out
    assert "vector: defaults on Pendulum-P-v0" in out
    assert re.search(r"aerr\s+AERRPolicy\s+batch 256, train_freq 1:\s+[0-9.]+ steps/s", out), out
    ratio = re.search(r"AERR / SB3 steps per second: ([0-9.]+)", out)
    assert ratio is not None and float(ratio.group(1)) > 0


def test_learn_refuses_bad_arguments(capsys):
    assert "--chunk and --rounds must be at least 1" in cli_error(capsys, learn.main, ["--chunk", "0"])


def test_update_vector_section_prints_a_ratio(capsys):
    update.main(["--sections", "vector", "--repeats", "1"])
    out = capsys.readouterr().out
    match = re.search(r"AERR\s+([0-9.]+) ms\s+SB3 MlpPolicy\s+([0-9.]+) ms\s+ratio ([0-9.]+)", out)
    assert match is not None, out
    assert "latent 32, lags (1, 2, 4, 8), sac_input='latent_past'" in out  # the vector defaults
    assert re.search(r"sac_input='latent'\s+[0-9.]+ ms\s+ratio [0-9.]+ to SB3, [0-9.]+ to the defaults", out), out


def test_dispatcher_knows_learn():
    assert dispatcher.BENCHMARKS["learn"] == "sb3_aerr.bench.learn"
    assert "learn" not in dispatcher.NEEDS_CURVES  # `bench all` runs it


def test_update_cpu_section_prints_a_ratio(capsys):
    update.main(["--sections", "cpu", "--repeats", "1"])
    out = capsys.readouterr().out
    assert "CPU configs on RoombaDock-v0 at 36 px, batch 32" in out
    match = re.search(r"AERR\s+([0-9.]+) ms\s+SB3 CnnPolicy \(4 frames\)\s+([0-9.]+) ms\s+ratio ([0-9.]+)", out)
    assert match is not None, out
    assert float(match.group(1)) > 0 and float(match.group(2)) > 0
    assert "latent 64, lags (1, 2, 4, 8, 16, 32)" in out  # the CPU config's
