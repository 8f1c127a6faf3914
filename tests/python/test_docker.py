"""docker/ read as files, on any machine (test_deployment.py builds and runs it where a Docker
engine is): the compose file and the Dockerfile are parsed, cross-checked against each other, and
the server command and configuration file they give the container are run through the real binary
(`--print-config`), so a flag or a field the server does not accept fails here, engine or not."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import yaml

from conftest import BINARY, ROOT

DOCKER = ROOT / "docker"


def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def public(image: str) -> str:
    """`${NAME:-default}` as compose reads it without NAME set: the public image."""
    return re.sub(r"\$\{\w+:-([^}]+)\}", r"\1", image)


def dockerfile() -> list[tuple[str, str]]:
    """(instruction, arguments) with continuation lines joined, and each `${ARG}` its default."""
    text = re.sub(r"\\\n\s*", " ", (DOCKER / "Dockerfile").read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    defaults = dict(a.split("=", 1) for i, a in out if i == "ARG" and "=" in a)
    return [(i, re.sub(r"\$\{(\w+)\}", lambda m: defaults.get(m.group(1), m.group(0)), a)) for i, a in out]


def dockerfile_args() -> list[tuple[str, str]]:
    text = (DOCKER / "Dockerfile").read_text()
    return [("ARG", a) for a in re.findall(r"^ARG (\S+=\S+)$", text, re.M)]


def container_files(tmp: Path) -> Path:
    """The container's configuration file, as the container sees it but with its secrets (made by
    docker/make-secrets.sh, as the README says) where /run/secrets is; returns its path."""
    secrets = tmp / "secrets"
    subprocess.run(["sh", str(DOCKER / "make-secrets.sh"), str(secrets)], check=True, capture_output=True)
    text = (DOCKER / "mluas.toml").read_text().replace("/run/secrets/", f"{secrets}/")
    (tmp / "mluas.toml").write_text(text)
    return tmp / "mluas.toml"


def container_config(command: list[str], tmp: Path) -> dict:
    """The effective configuration the container's command gives, from the real binary, after the
    binary has checked it would start with it (secrets read, access model satisfied)."""
    config = container_files(tmp)
    args = [str(config) if a == "/etc/mluas/mluas.toml" else a for a in command]
    check = subprocess.run([str(BINARY), *args, "--check-config"], capture_output=True, text=True, timeout=30)
    assert check.returncode == 0 and "configuration ok: access protected" in check.stdout, check.stderr
    out = subprocess.run([str(BINARY), *args, "--print-config"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    return tomllib.loads(out.stdout)


def test_compose_runs_the_server_against_the_router_with_its_ports_published(tmp_path):
    c = compose()
    server, router = c["services"]["server"], c["services"]["zenohd"]
    assert (ROOT / server["build"]["dockerfile"]).resolve() == (DOCKER / "Dockerfile").resolve()
    assert (DOCKER / server["build"]["context"]).resolve() == ROOT.resolve()
    assert "zenohd" in server["depends_on"]
    cfg = container_config(server["command"], tmp_path)
    assert cfg["zenoh"]["connect"] == ["tcp/zenohd:7447"]
    assert any(e.endswith(":7447") for e in router["command"]) and "--no-multicast-scouting" in router["command"]
    assert router["init"] is True, "zenohd as PID 1 ignores SIGTERM: a restart would wait for the kill"
    assert cfg["access"]["mode"] == "protected" and cfg["zenoh"]["listen"] == []
    assert cfg["zenoh"]["user"] == "server"
    published = {public(p).split(":", 1)[1] for p in server["ports"]}
    http_port = cfg["http"]["listen"].rsplit(":", 1)[1]
    assert cfg["http"]["listen"].startswith("0.0.0.0:")
    assert {f"{http_port}/tcp", cfg["mavlink"]["udp_listen"].rsplit(":", 1)[1] + "/udp"} <= published
    assert {a.rsplit(":", 1)[1] + "/tcp" for a in cfg["mavlink"]["tcp_listen"]} <= published
    assert server["healthcheck"]["test"][-1] == f"http://127.0.0.1:{http_port}/api/v1/health"
    # The router is the Zenoh the server is built with.
    zenoh = re.search(r'^zenoh = \{ version = "=([0-9.]+)"', (ROOT / "Cargo.toml").read_text(), re.M).group(1)
    assert public(router["image"]) == f"eclipse/zenoh:{zenoh}"
    assert re.search(rf"zenohd@{re.escape(zenoh)}\b", (DOCKER / "zenohd.Dockerfile").read_text()), "the local router too"
    args = server["build"]["args"]
    assert {k: public(v) for k, v in args.items()} == {
        k: v for k, v in (a.split("=", 1) for i, a in dockerfile_args()) if k in args}
    for cmd in (["docker", "compose"], ["docker-compose"]):
        if shutil.which(cmd[0]) and subprocess.run([*cmd, "version"], capture_output=True).returncode == 0:
            check = subprocess.run([*cmd, "-f", str(DOCKER / "compose.yaml"), "config", "-q"],
                                   capture_output=True, text=True)
            assert check.returncode == 0, check.stderr


def test_the_dockerfile_builds_in_stages_and_runs_unprivileged(tmp_path):
    ins = dockerfile()
    froms = [a for i, a in ins if i == "FROM"]
    assert len(froms) == 2 and froms[0].endswith(" AS build") and "slim" in froms[1], froms
    rust = re.match(r"rust:(\d+)\.(\d+)", froms[0]).groups()
    want = re.search(r'^rust-version = "(\d+)\.(\d+)"', (ROOT / "Cargo.toml").read_text(), re.M).groups()
    assert tuple(map(int, rust)) >= tuple(map(int, want))
    run_stage = ins[[k for k, (i, _) in enumerate(ins) if i == "FROM"][1]:]
    users = [a for i, a in run_stage if i == "USER"]
    assert users and users[-1] not in ("root", "0")
    copies = [a for i, a in run_stage if i == "COPY"]
    assert any(a.startswith("--from=build ") and a.endswith("/usr/local/bin/mluas-server") for a in copies)
    for i, a in ins:
        if i == "COPY" and not a.startswith("--from"):
            for src in a.split()[:-1]:
                assert (ROOT / src).exists(), src
    exposed = {p for i, a in run_stage if i == "EXPOSE" for p in a.split()}
    published = {public(p).split(":", 1)[1] for p in compose()["services"]["server"]["ports"]}
    assert published <= exposed
    health = next(a for i, a in run_stage if i == "HEALTHCHECK")
    assert "http://127.0.0.1:8080/api/v1/health" in health
    cmd = next(a for i, a in run_stage if i == "CMD")
    assert container_config(json.loads(cmd), tmp_path)["mavlink"]["outputs"] == []


def test_compose_mounts_every_secret_the_configuration_names_and_the_router_is_protected(tmp_path):
    c = compose()
    server, router = c["services"]["server"], c["services"]["zenohd"]
    named = set(re.findall(r"/run/secrets/(\w+)", (DOCKER / "mluas.toml").read_text()))
    assert named == {"api_token", "signing_passphrase", "zenoh_server"} and named <= set(server["secrets"])
    assert router["secrets"] == ["zenoh_users"]
    # Every secret compose mounts is one make-secrets.sh makes, at the path compose reads it from.
    made = tmp_path / "secrets"
    subprocess.run(["sh", str(DOCKER / "make-secrets.sh"), str(made)], check=True, capture_output=True)
    for name, spec in c["secrets"].items():
        assert (DOCKER / spec["file"]).resolve() == (ROOT / "secrets" / name).resolve()
        assert (made / name).read_text().strip(), name
    # The router runs the ACL file the README documents, with the mounted dictionary.
    mounts = {v.split(":")[1]: (DOCKER / v.split(":")[0]).resolve() for v in router["volumes"]}
    config = next(a.split("=", 1)[1] for a in router["command"] if a.startswith("--config="))
    assert mounts[config] == (ROOT / "docs" / "zenoh" / "protected.json5").resolve()
    assert '--cfg=transport/auth/usrpwd/dictionary_file:"/run/secrets/zenoh_users"' in router["command"]


def pins(path: Path) -> dict[str, str]:
    lines = [line.strip() for line in path.read_text().splitlines()]
    return dict(line.lower().split("==") for line in lines if line and not line.startswith("#"))


def test_the_containers_python_packages_are_the_suites_pins():
    """The clients' and the campaign nodes' images install what the suite tests against."""
    suite = pins(ROOT / "tests" / "requirements.txt")
    for path in (ROOT / "tests" / "docker" / "requirements.txt", DOCKER / "campaign-requirements.txt"):
        theirs = pins(path)
        assert {k: suite.get(k) for k in theirs} == theirs, path


def test_the_campaign_cluster_shares_one_volume_and_the_nodes_one_image():
    """docker/campaign.yaml: a head with no CPUs and workers joining it, every node on the same image
    with the volume at /campaigns (where the shards write and the driver merges), built on the
    server's image; and the files the node image copies are in the build context."""
    c = yaml.safe_load((DOCKER / "campaign.yaml").read_text())
    head, worker = c["services"]["head"], c["services"]["worker"]
    assert head["image"] == worker["image"] == "mluas-campaign:0.3.0"
    assert head["volumes"] == worker["volumes"] == ["campaigns:/campaigns"] and "campaigns" in c["volumes"]
    assert "--num-cpus=0" in head["command"] and "--port=6379" in head["command"]
    assert "--address=head:6379" in worker["command"] and worker["deploy"]["replicas"] == 2
    assert public(head["build"]["args"]["SERVER_IMAGE"]) == compose()["services"]["server"]["image"]
    node = (DOCKER / "campaign.Dockerfile").read_text()
    ignore = (ROOT / ".dockerignore").read_text().splitlines()
    for src in re.findall(r"^COPY (?!--from=)(\S+) ", node, re.M):
        assert f"!{src}" in ignore, f"{src} is left out of the build context by .dockerignore"


def test_the_image_builds_every_crate_of_the_workspace():
    """Every workspace member (a new crate too) is copied into the build stage and let through
    the .dockerignore: once, a crate added without it broke `docker build` with cargo's 101."""
    members = tomllib.loads((ROOT / "Cargo.toml").read_text())["workspace"]["members"]
    copied = {a.split()[0] for i, a in dockerfile() if i == "COPY" and not a.startswith("--from")}
    allowed = {line[1:] for line in (ROOT / ".dockerignore").read_text().splitlines() if line.startswith("!")}
    for member in members:
        assert member in copied, f"docker/Dockerfile does not COPY {member}"
        assert member in allowed, f".dockerignore does not let {member} through"
