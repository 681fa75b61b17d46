"""Loading runs without unpickling (pdrl.agents.weights, pdrl.experiments.runs.load_policy) and
published agents (pdrl publish), on tiny runs of the training command (TinyHighway, no SUMO).

The policy rebuilt from a run's config and its tensors is the one ``PDRLDQN.load`` gives (same
tensors, same greedy actions); a crafted zip whose cloudpickled ``policy_class`` would run code is
refused without running it; a published folder reads back as its run and is refused when a byte of
it changed."""

from __future__ import annotations

import base64
import contextlib
import io
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch as th
from safetensors.torch import load_file

from pdrl.agents import PDRLDQN, mean_weights
from pdrl.agents.weights import (
    MANIFEST,
    WEIGHTS,
    ModelFileError,
    pickled_reference,
    safetensors_bytes,
    sha256_hex,
)
from pdrl.cli import main as pdrl_main
from pdrl.experiments import evaluate, publish
from pdrl.experiments.runs import load_agent, load_policy, read_run, read_training_log
from pdrl.experiments.train import main as train_main

TINY = "tests.agents.tiny_env:TinyHighway-v0"
VARIANTS = ("dqn", "double", "averaged", "duelling", "noisy")


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory) -> dict[str, Path]:
    """One 200-step run per variant (best and final model), trained in-process on TinyHighway."""
    root = tmp_path_factory.mktemp("tiny_runs")
    runs = {}
    for v in VARIANTS:
        argv = ["--env-id", TINY, "--variant", v, "--timesteps", "200", "--seed", "3", "--net-arch", "32", "32",
                "--learning-starts", "50", "--no-progress", "--eval-every", "100", "--eval-episodes", "2",
                "--checkpoint-every", "0", "--target-update-interval", "50", "--runs-dir", str(root / v)]
        assert train_main(argv) == 0
        (runs[v],) = (root / v).iterdir()
    return runs


def _obs(n: int = 64) -> np.ndarray:
    return np.random.default_rng(0).uniform(size=(n, 6)).astype(np.float32)


def _same_as_sb3(run_dir: Path, zip_path: Path, model: str = "best") -> None:
    """load_policy / load_agent of the run give PDRLDQN.load's tensors, Q-values and greedy actions."""
    run = read_run(run_dir, model=model)
    policy = load_policy(run)
    sb3 = PDRLDQN.load(zip_path, device="cpu")
    ours, theirs = policy.state_dict(), sb3.policy.state_dict()
    assert ours.keys() == theirs.keys() and all(ours[k].equal(theirs[k]) for k in ours)
    obs = _obs()
    with th.no_grad(), mean_weights(policy.q_net):
        np.testing.assert_array_equal(policy.q_net(th.as_tensor(obs)).numpy(), sb3.q_values(obs))
    act = load_agent(run)
    assert [act(o) for o in obs] == [int(sb3.predict(o, deterministic=True)[0]) for o in obs]


@pytest.mark.parametrize("variant", VARIANTS)
def test_policy_from_config_and_tensors_is_the_sb3_loaded_one(tiny_runs, variant):
    d = tiny_runs[variant]
    _same_as_sb3(d, d / "best_model.zip", "best")
    _same_as_sb3(d, d / "final_model.zip", "final")


# --- crafted and broken zips ----------------------------------------------------------------------


class _Touch:
    """Unpickled, creates ``path`` (what a crafted field of a model zip can do: run any code)."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return exec, (f"open({self.path!r}, 'w').close()",)


def _rewrite_zip(src: Path, dst: Path, **entries: bytes) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            zout.writestr(name, entries.pop(name, zin.read(name)))
        for name, data in entries.items():
            zout.writestr(name, data)


def _with_data_field(src: Path, dst: Path, field: str, obj: object) -> None:
    """``src`` with one cloudpickled field of its ``data`` entry replaced by ``obj`` (as SB3 writes it)."""
    with zipfile.ZipFile(src) as z:
        data = json.loads(z.read("data"))
    data[field] = {":type:": "<class 'type'>", ":serialized:": base64.b64encode(pickle.dumps(obj)).decode()}
    _rewrite_zip(src, dst, data=json.dumps(data).encode())


def _copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("tb", "checkpoints"))
    return dst


def _one_line_error(exc: pytest.ExceptionInfo, path: Path) -> str:
    text = str(exc.value)
    assert "\n" not in text and text.startswith(f"{path}: "), text
    return text


def test_a_crafted_policy_class_is_refused_and_never_runs(tiny_runs, tmp_path):
    run = _copy_run(tiny_runs["dqn"], tmp_path / tiny_runs["dqn"].name)
    live, marker = tmp_path / "ran-in-sb3-load", tmp_path / "ran-in-pdrl-load"
    # what PDRLDQN.load does with such a file: it runs the payload
    _with_data_field(run / "final_model.zip", tmp_path / "live.zip", "policy_class", _Touch(live))
    with contextlib.suppress(Exception):
        PDRLDQN.load(tmp_path / "live.zip", device="cpu")
    assert live.exists(), "the payload should be live: PDRLDQN.load unpickles policy_class"
    for name in ("best_model.zip", "final_model.zip"):
        _with_data_field(tiny_runs["dqn"] / name, run / name, "policy_class", _Touch(marker))
    with pytest.raises(ModelFileError) as err:
        load_policy(read_run(run))
    text = _one_line_error(err, run / "best_model.zip")
    assert "policy_class" in text and "builtins.exec" in text and "nothing in the file was unpickled" in text
    assert not marker.exists()


def test_pdrl_evaluate_refuses_a_crafted_zip_in_one_line(tiny_runs, tmp_path, capsys):
    run = _copy_run(tiny_runs["dqn"], tmp_path / tiny_runs["dqn"].name)
    marker = tmp_path / "ran"
    _with_data_field(tiny_runs["dqn"] / "best_model.zip", run / "best_model.zip", "policy_class", _Touch(marker))
    out = tmp_path / "results"
    assert evaluate.main([str(run), "--rule-based", "", "--no-progress", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"pdrl evaluate: error: {run / 'best_model.zip'}: "), err
    assert "Traceback" not in err and not marker.exists() and not (out / "episodes.csv").exists()


@pytest.mark.parametrize("field", ["lr_schedule", "observation_space", "policy_kwargs", "exploration_schedule"])
def test_payloads_in_the_other_fields_are_never_read(tiny_runs, tmp_path, field):
    run = _copy_run(tiny_runs["noisy"], tmp_path / tiny_runs["noisy"].name)
    marker = tmp_path / "ran"
    _with_data_field(tiny_runs["noisy"] / "best_model.zip", run / "best_model.zip", field, _Touch(marker))
    _same_as_sb3(run, tiny_runs["noisy"] / "best_model.zip")  # the config stands in for the field
    assert not marker.exists()


def _policy_pth(src: Path) -> bytes:
    with zipfile.ZipFile(src) as z:
        return z.read("policy.pth")


def _torch_bytes(obj: object) -> bytes:
    buf = io.BytesIO()
    th.save(obj, buf)
    return buf.getvalue()


def test_malformed_model_files_are_refused_in_one_line(tiny_runs, tmp_path):
    src = tiny_runs["dqn"]
    marker = tmp_path / "ran"
    state = th.load(io.BytesIO(_policy_pth(src / "final_model.zip")), weights_only=True)
    cases = {
        "garbage": (lambda p: p.write_bytes(b"not a zip at all"), "not a readable model zip"),
        "empty": (lambda p: p.write_bytes(b""), "not a readable model zip"),
        "no-policy": (lambda p: _rewrite_zip_without(src / "final_model.zip", p, "policy.pth"), "no policy.pth"),
        "no-data": (lambda p: _rewrite_zip_without(src / "final_model.zip", p, "data"), "no 'data' entry"),
        "bad-pth": (lambda p: _rewrite_zip(src / "final_model.zip", p, **{"policy.pth": b"\x00" * 100}),
                    "policy.pth is not a state dict of tensors"),
        "pickle-in-pth": (lambda p: _rewrite_zip(src / "final_model.zip", p, **{
            "policy.pth": _torch_bytes({**state, "x": _Touch(marker)})}), "policy.pth is not a state dict of tensors"),
        "not-a-dict": (lambda p: _rewrite_zip(src / "final_model.zip", p, **{
            "policy.pth": _torch_bytes([1, 2])}), "policy.pth is not a state dict"),
        "missing-tensor": (lambda p: _rewrite_zip(src / "final_model.zip", p, **{
            "policy.pth": _torch_bytes({k: v for k, v in state.items() if "out.bias" not in k})}),
            "does not fit its run's config (variant dqn"),
        "wrong-shape": (lambda p: _rewrite_zip(src / "final_model.zip", p, **{
            "policy.pth": _torch_bytes({**state, "q_net.q_net.trunk.2.weight": th.zeros(32, 31)})}),
            "wrong shape/dtype: q_net.q_net.trunk.2.weight (32, 31) float32 (expected (32, 32) float32)"),
        "float64": (lambda p: _rewrite_zip(src / "final_model.zip", p, **{
            "policy.pth": _torch_bytes({k: v.double() if v.is_floating_point() else v for k, v in state.items()})}),
            "float64 (expected"),
        "other-class": (lambda p: _with_data_field(src / "final_model.zip", p, "policy_class", dict),
                        "is a reference to builtins.dict, not a reference to pdrl.agents.policies.PDRLPolicy"),
    }
    for name, (make, message) in cases.items():
        run = _copy_run(src, tmp_path / name)
        (run / "best_model.zip").unlink()
        make(run / "final_model.zip")
        with pytest.raises(ModelFileError) as err:
            load_policy(read_run(run))
        assert message in _one_line_error(err, run / "final_model.zip"), name
    assert not marker.exists()


def _rewrite_zip_without(src: Path, dst: Path, entry: str) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            if name != entry:
                zout.writestr(name, zin.read(name))


@pytest.mark.parametrize(("agent", "message"), [
    ({"variant": "duelling"}, "missing q_net.q_net.advantage.bias"),
    ({"variant": "noisy"}, "variant noisy (dueling=False, noisy=True"),
    ({"variant": "averaged"}, "missing n_snapshots"),
    ({"net_arch": [64, 64]}, "net_arch [64, 64]"),
])
def test_a_model_that_does_not_fit_its_config_is_refused(tiny_runs, tmp_path, agent, message):
    """The config says another variant or other widths than the file holds."""
    run = _copy_run(tiny_runs["dqn"], tmp_path / tiny_runs["dqn"].name)
    cfg = json.loads((run / "config.json").read_text())
    cfg["agent"].update({"double": None, "dueling": None, "noisy": None, "averaged_k": None, **agent})
    (run / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ModelFileError) as err:
        load_policy(read_run(run))
    text = _one_line_error(err, run / "best_model.zip")
    assert "does not fit its run's config" in text and message in text


def test_pickled_reference_reads_opcodes_only():
    assert pickled_reference(pickle.dumps(dict)) == (("builtins", "dict"), "")
    for protocol in (2, 3, 4, 5):
        ref, _ = pickled_reference(pickle.dumps(PDRLDQN, protocol=protocol))
        assert ref == ("pdrl.agents.dqn", "PDRLDQN")
    ref, what = pickled_reference(pickle.dumps(_Touch(Path("/nonexistent/x"))))
    assert ref is None and "calls builtins.exec" in what
    assert pickled_reference(b"\x80\x05garbage")[0] is None


# --- published agents ------------------------------------------------------------------------------


def test_publish_writes_small_folders_that_read_back_as_their_runs(tiny_runs, tmp_path, capsys):
    out = tmp_path / "agents"
    dirs = [tiny_runs[v] for v in VARIANTS]
    assert publish.main([*map(str, dirs), "--out", str(out)]) == 0
    assert len(capsys.readouterr().out.splitlines()) == len(dirs)
    for d in dirs:
        pub = out / d.name
        assert sorted(p.name for p in pub.iterdir()) == ["config.json", "manifest.json", "model.safetensors",
                                                         "training.csv.gz"]
        assert (pub / "config.json").read_bytes() == (d / "config.json").read_bytes()
        m = json.loads((pub / MANIFEST).read_text())
        run, back = read_run(d), read_run(pub)
        assert (back.name, back.variant, back.state, back.seed, back.traffic, back.env_kwargs) == (
            run.name, run.variant, run.state, run.seed, run.traffic, run.env_kwargs)
        assert (m["variant"], m["state"], m["seed"], m["model"], m["source_model"]) == (
            run.variant, run.state, 3, "best", "best_model.zip")
        assert m["training_episodes"] == len((d / "episodes.csv").read_text().splitlines()) - 1
        assert m["training_commit"] == json.loads((d / "run_info.json").read_text())["git_commit"]
        assert m["cpu_model"] == json.loads((d / "run_info.json").read_text())["cpu_model"]
        assert m["cpu_capability"] == json.loads((d / "run_info.json").read_text())["cpu_capability"]
        assert m["cpu_capability"] == m["published_with"]["cpu_capability"] and m["cpu_capability"]  # e.g. AVX2
        weights = (pub / WEIGHTS).read_bytes()
        assert m["weights_sha256"] == sha256_hex(weights) and m["weights_bytes"] == len(weights) < 300_000
        assert m["source_model_sha256"] == sha256_hex((d / "best_model.zip").read_bytes())
        assert m["network"]["net_arch"] == [32, 32] and m["network"]["observation_shape"] == [6]
        # the training log (the loss and score figures) reads back from the folder as from the run
        want = read_training_log(d)
        got = read_training_log(pub)
        assert m["training_log_sha256"] == sha256_hex((pub / "training.csv.gz").read_bytes())
        pd.testing.assert_frame_equal(got[["episode", "timesteps"]], want[["episode", "timesteps"]], check_dtype=False)
        np.testing.assert_allclose(got[["score", "loss"]], want[["score", "loss"]], rtol=1e-5)
        # the same greedy policy as the SB3 zip, from the folder alone
        _same_q_net(load_policy(back), PDRLDQN.load(d / "best_model.zip", device="cpu"))
    # publishing again gives the same bytes; an existing folder needs --force
    first = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert publish.main([str(dirs[0]), "--out", str(out)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert publish.main([*map(str, dirs), "--out", str(out), "--force"]) == 0
    again = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert again == first
    # a published folder publishes as itself, and a renamed one still evaluates as its run
    assert publish.main([str(out / dirs[0].name), "--out", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again" / dirs[0].name / WEIGHTS).read_bytes() == (out / dirs[0].name / WEIGHTS).read_bytes()
    shutil.copytree(out / dirs[0].name, tmp_path / "renamed")
    assert read_run(tmp_path / "renamed").name == dirs[0].name


def _same_q_net(policy, sb3: PDRLDQN) -> None:
    obs = _obs()
    with th.no_grad(), mean_weights(policy.q_net):
        np.testing.assert_array_equal(policy.q_net(th.as_tensor(obs)).numpy(), sb3.q_values(obs))
    actions, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, sb3.predict(obs, deterministic=True)[0])


def _published(tiny_runs, tmp_path) -> Path:
    out = tmp_path / "agents"
    (pub,) = publish.publish([tiny_runs["noisy"]], out)
    return pub


def _flip_byte(path: Path, at: int) -> None:
    data = bytearray(path.read_bytes())
    data[at] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_tampered_published_folder_is_refused(tiny_runs, tmp_path, capsys):
    pub = _published(tiny_runs, tmp_path)
    weights = pub / WEIGHTS
    _flip_byte(weights, len(weights.read_bytes()) - 5)  # one byte of one weight
    with pytest.raises(ModelFileError) as err:
        load_policy(read_run(pub))
    assert "does not match manifest.json" in _one_line_error(err, weights)
    out = tmp_path / "results"
    assert evaluate.main([str(pub), "--rule-based", "", "--no-progress", "--out", str(out)]) == 2
    err_text = capsys.readouterr().err
    assert err_text.count("\n") == 1 and err_text.startswith(f"pdrl evaluate: error: {weights}: sha256 "), err_text
    assert not (out / "episodes.csv").exists()


def test_a_tampered_training_log_is_refused(tiny_runs, tmp_path):
    pub = _published(tiny_runs, tmp_path)
    log = pub / "training.csv.gz"
    _flip_byte(log, len(log.read_bytes()) - 12)
    with pytest.raises(ModelFileError) as err:
        read_training_log(pub)
    assert "does not match manifest.json" in _one_line_error(err, log)


def test_published_files_that_do_not_fit_are_refused(tiny_runs, tmp_path):
    base = _published(tiny_runs, tmp_path)

    def case(name: str) -> Path:
        return Path(shutil.copytree(base, tmp_path / name))

    def manifest(pub: Path, **changes) -> None:
        m = json.loads((pub / MANIFEST).read_text())
        m.update(changes)
        (pub / MANIFEST).write_text(json.dumps(m))

    def refused(pub: Path, path: Path, message: str) -> None:
        with pytest.raises(ModelFileError) as err:
            load_policy(read_run(pub))
        assert message in _one_line_error(err, path)

    pub = case("config")
    (pub / "config.json").write_text((pub / "config.json").read_text().replace('"seed": 3', '"seed": 4'))
    refused(pub, pub / "config.json", "does not match manifest.json")
    pub = case("manifest-json")
    (pub / MANIFEST).write_text("{")
    refused(pub, pub / MANIFEST, "not valid JSON")
    pub = case("manifest-key")
    manifest(pub, weights_sha256=None)
    refused(pub, pub / MANIFEST, "'weights_sha256' missing or not a str")
    pub = case("manifest-path")
    manifest(pub, weights_file="../../best_model.zip")
    refused(pub, pub / MANIFEST, "weights_file must be 'model.safetensors'")
    pub = case("manifest-variant")
    manifest(pub, variant="dqn")
    refused(pub, pub / MANIFEST, "says variant 'dqn', its config.json 'noisy'")
    pub = case("size")
    manifest(pub, weights_bytes=12)
    refused(pub, pub / WEIGHTS, "but manifest.json says 12")
    # tensors that hash as the manifest says but do not fit the config
    pub = case("shapes")
    state = load_file(pub / WEIGHTS)
    data = safetensors_bytes({**state, "q_net.q_net.trunk.2.weight_mu": th.zeros(32, 31)})
    (pub / WEIGHTS).write_bytes(data)
    manifest(pub, weights_sha256=sha256_hex(data), weights_bytes=len(data))
    refused(pub, pub / WEIGHTS, "does not fit its run's config (variant noisy (dueling=False, noisy=True, "
                                "averaged_k=1), net_arch [32, 32], observation shape (6,), 3 actions): wrong "
                                "shape/dtype: q_net.q_net.trunk.2.weight_mu (32, 31) float32")
    pub = case("no-layers")
    data = safetensors_bytes({"x": th.zeros(3)})
    (pub / WEIGHTS).write_bytes(data)
    manifest(pub, weights_sha256=sha256_hex(data), weights_bytes=len(data))
    refused(pub, pub / WEIGHTS, "no Q-network layers")
    pub = case("not-safetensors")
    data = b"\x08\x00\x00\x00\x00\x00\x00\x00{broken}"
    (pub / WEIGHTS).write_bytes(data)
    manifest(pub, weights_sha256=sha256_hex(data), weights_bytes=len(data))
    refused(pub, pub / WEIGHTS, "not a safetensors file")


def test_pdrl_publish_errors_are_one_line(tiny_runs, tmp_path, capsys):
    run = _copy_run(tiny_runs["dqn"], tmp_path / tiny_runs["dqn"].name)
    (run / "best_model.zip").write_bytes(b"junk")
    assert pdrl_main(["publish", str(run), "--out", str(tmp_path / "agents")]) == 2  # registered in `pdrl`
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"pdrl publish: error: {run / 'best_model.zip'}: ")
    assert not (tmp_path / "agents").exists()
