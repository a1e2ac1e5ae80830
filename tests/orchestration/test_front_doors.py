"""``ela gst|prograsp|cliprt``: overrides checked before any upload, the driver's log streamed with its
run id and MLflow link, ``--local`` in process; and ``key=value`` for every command's --flags."""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
import types
from pathlib import Path

import pytest

from ela.orchestration import cli
from ela.orchestration.commands import jobs
from ela.orchestration.commands.help_text import static_configure
from ela.orchestration.commands.key_value import as_flags

HEAVY = ("torch", "ray", "mujoco", "mlflow", "open_clip", "zenoh")


def test_the_three_jobs_are_front_doors_with_their_configs():
    for name, job in jobs.JOBS.items():
        command = cli.COMMANDS[name]
        assert command.module == "commands.jobs" and command.presets == name
        assert (jobs.PACKAGE_ROOT / job.driver).is_file()
        # the driver module defines (or re-exports) the config class the help reads
        assert command.config.partition(":")[2] in (jobs.PACKAGE_ROOT / job.driver).read_text()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["iteratons=3"],
            "no key 'iteratons' in ela.orchestration.gst.config:GSTConfig; did you mean iterations?",
        ),
        (
            ["preset=smok"],
            "no preset 'smok' in orchestration/gst/conf/; known presets: default, paper, smoke",
        ),
        (["iterations"], "'iterations' is not key=value"),
    ],
)
def test_a_bad_override_fails_in_this_process_without_torch_or_ray(argv, message):
    code = (
        "import sys\nfrom ela.orchestration.cli import main\n"
        f"print('RC', main(['gst', *{argv!r}]))\n"
        f"print('HEAVY', sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "RC 2" in out.stdout and out.stdout.rstrip().endswith("HEAVY []"), out.stdout + out.stderr
    assert message in out.stderr


def test_good_overrides_pass_the_check():
    jobs.check_overrides("gst", ["preset=smoke", "iterations=2", "clip.pretrained=", "findings.no_ppl=abc"])
    jobs.check_overrides("cliprt", ["variants=[cliprt,bc]", "model.clip.name=ela-tiny", "seeds=2"])


LOG = [
    "Job 'raysubmit_AbC123' submitted successfully\n",
    "Tailing logs until the job exits (disable with --no-wait):\n",
    "[gst] run 0f1e2d3c4b5a69788796a5b4c3d2e1f0 in /home/runs/0f1e2d3c4b5a69788796a5b4c3d2e1f0\n",
    "[gst] scenes: 3/3 shards\n",
]
RUN = "0f1e2d3c4b5a69788796a5b4c3d2e1f0"


def test_the_watch_prints_the_run_link_once_and_a_summary(monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    out = io.StringIO()
    watch = jobs.RunWatch("gst", 5000, out)
    for line in LOG + LOG:
        watch.feed(line)
    assert watch.submission == "raysubmit_AbC123"
    assert (
        out.getvalue() == f"[ela] MLflow run {RUN}: http://127.0.0.1:5000/#/runs/{RUN} (`ela ui` serves it)\n"
    )
    assert (
        watch.summary("gst", 0) == f"[ela] gst exited 0: run {RUN}, MLflow http://127.0.0.1:5000/#/runs/{RUN}"
    )
    assert watch.summary("gst", 1).endswith(f"; `ela gst resume={RUN}` continues it")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://mlflow.lab:8080/")
    assert watch.link() == f"http://mlflow.lab:8080/#/runs/{RUN}"
    assert (
        jobs.RunWatch("gst", 5000, out)
        .summary("gst", 1)
        .endswith("before naming its run (see the log above)")
    )


def _fake_cluster(monkeypatch, driver_code: str, calls: list) -> None:
    """The cluster module with no Ray: no cluster running, `up` recorded, the submission a python -c."""
    from ela.platform import cluster

    info = types.SimpleNamespace(dashboard_url="http://127.0.0.1:8265")
    monkeypatch.setattr(cluster, "running_cluster", lambda: None)
    monkeypatch.setattr(cluster, "up", lambda: calls.append("up") or info)

    def submit_command(entrypoint, working_dir):
        calls.append((entrypoint, working_dir))
        return [sys.executable, "-c", driver_code]

    monkeypatch.setattr(cluster, "submit_command", submit_command)


def test_submit_starts_the_cluster_streams_the_log_and_passes_the_exit_status(monkeypatch, capsys):
    calls: list = []
    code = "import sys\n" + "".join(f"print({line.rstrip()!r})\n" for line in LOG) + "sys.exit(1)\n"
    _fake_cluster(monkeypatch, code, calls)
    assert cli.main(["gst", "preset=smoke", "ui_port=5001"]) == 1
    out = capsys.readouterr().out
    assert calls == ["up", (["python", "orchestration/gst_iter.py", "preset=smoke"], str(jobs.PACKAGE_ROOT))]
    assert out.startswith("[ela] ray cluster started: http://127.0.0.1:8265")
    assert "[gst] scenes: 3/3 shards\n" in out  # the job's log, streamed
    assert f"[ela] MLflow run {RUN}: http://127.0.0.1:5001/#/runs/{RUN}" in out
    assert out.rstrip().splitlines()[-1].startswith(f"[ela] gst exited 1: run {RUN}")


def test_local_runs_the_driver_here_and_still_finds_its_run(monkeypatch, capsys):
    driver = types.ModuleType("fake_driver")
    seen: list = []

    def main(argv):
        seen.append(argv)
        print(LOG[2], end="")  # what StagedJob.say prints first
        return 0

    driver.main = main
    monkeypatch.setitem(sys.modules, "fake_driver", driver)
    monkeypatch.setitem(jobs.JOBS, "gst", jobs.Job("orchestration/gst_iter.py", "fake_driver", "gst"))
    assert cli.main(["gst", "--local", "seeds=2"]) == 0
    out = capsys.readouterr().out
    assert seen == [["seeds=2"]] and f"[ela] MLflow run {RUN}:" in out
    assert (
        out.rstrip().splitlines()[-1]
        == f"[ela] gst exited 0: run {RUN}, MLflow http://127.0.0.1:5000/#/runs/{RUN}"
    )


# ---- key=value for --flags


def _parser(configure) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ela x", exit_on_error=False)
    configure(parser)
    return parser


def test_key_value_names_a_flag_with_underscores_dots_or_dashes():
    def configure(parser):
        parser.add_argument("keyexpr", nargs="?", default="ela/**")
        parser.add_argument("--image-size", type=int, default=128)
        parser.add_argument("--llm-base-url", default="")
        parser.add_argument("--paraphrase", action="store_true")
        parser.add_argument("--listen", action="append")
        parser.add_argument("--T", type=int, default=3)
        parser.add_argument("--instruction", default="")

    parser = _parser(configure)
    argv = [
        "image_size=64",
        "llm.base_url=http://h:1/v1",
        "paraphrase=true",
        "listen=tcp/a:1",
        "listen=tcp/b:2",
    ]
    argv += ["T=2", "--instruction", "volume=loud", "other=1"]  # a flag's own value stays as it is
    assert as_flags(parser, argv) == [
        "--image-size=64", "--llm-base-url=http://h:1/v1", "--paraphrase", "--listen=tcp/a:1",
        "--listen=tcp/b:2", "--T=2", "--instruction", "volume=loud", "other=1",
    ]  # fmt: skip
    args = parser.parse_args(as_flags(parser, ["image-size=64", "paraphrase=false", "ela/x"]))
    assert (args.image_size, args.paraphrase, args.keyexpr) == (64, False, "ela/x")
    with pytest.raises(SystemExit):
        as_flags(parser, ["paraphrase=maybe"])


def test_cluster_up_takes_key_value_and_submit_keeps_what_follows_the_double_dash():
    from ela.orchestration.commands import cluster

    parser = _parser(cluster.configure)
    argv = ["up", "num_cpus=2", "port=0", "dashboard_port=0"]
    args = parser.parse_args(as_flags(parser, argv))
    assert (args.action, args.num_cpus, args.port, args.dashboard_port) == ("up", 2, 0, 0)
    submit = ["submit", "--", "python", "orchestration/gst_iter.py", "working_dir=x"]
    assert as_flags(parser, submit) == submit


def test_a_config_key_stays_an_override_and_the_commands_switches_read_key_value():
    parser = _parser(static_configure("ela.orchestration.commands.pretrain_clip"))
    argv = ["preset=smoke", "force=true", "train.epochs=4"]
    keys = cli._config_keys(cli.COMMANDS["pretrain-clip"])
    args = parser.parse_args(as_flags(parser, argv, lambda: keys))
    assert (args.preset, args.force, args.overrides) == ("smoke", True, ["train.epochs=4"])
    parser = _parser(jobs.configure)
    keys = cli._config_keys(cli.COMMANDS["cliprt"])  # CliprtAblationConfig has a preset key
    args = parser.parse_args(as_flags(parser, ["preset=smoke", "local=true", "ui_port=5001"], lambda: keys))
    assert (args.overrides, args.local, args.ui_port) == (["preset=smoke"], True, 5001)


@pytest.mark.slow  # the PROGrasp smoke job (the quickest of the three) through `ray job submit`
@pytest.mark.timeout(1200)
def test_ela_prograsp_submits_to_the_running_cluster_and_prints_the_run(job_cluster) -> None:
    from jobs import ELA
    from mlflow.tracking import MlflowClient

    env = job_cluster.env  # the cluster's own ELA_HOME: `ela cliprt` finds the cluster `up` recorded there
    proc = subprocess.run(
        [ELA, "prograsp", "preset=smoke", "telemetry=false"],
        cwd=Path("/"),  # anywhere: the working dir uploaded is the ela package
        env=env,
        capture_output=True,
        text=True,
        timeout=1100,
    )
    out = proc.stdout
    assert proc.returncode == 0, (out + proc.stderr)[-4000:]
    assert "ray cluster started" not in out and "findings: prograsp" in out
    link = next(line for line in out.splitlines() if line.startswith("[ela] MLflow run "))
    run_id = link.split()[3].rstrip(":")
    assert link.endswith(f"http://127.0.0.1:5000/#/runs/{run_id} (`ela ui` serves it)")
    assert out.rstrip().splitlines()[-1].startswith(f"[ela] prograsp exited 0: run {run_id}")
    home = Path(env["ELA_HOME"])
    run = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db").get_run(run_id)
    assert run.info.status == "FINISHED" and run.info.experiment_id
