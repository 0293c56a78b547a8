"""Make a test certificate authority and the certificates of configs/zenoh-robot.json5.

Writes into ``--out DIR`` (default ``certs/``; created, mode 0700):

- ``ca.pem``, ``ca-key.pem``: a self-signed certificate authority (EC P-256). Keep ``ca-key.pem``
  off the robot: whoever has it can mint a commander certificate.
- ``router.pem``, ``router-key.pem``: the daemon's (the Zenoh router's) certificate, with the
  host names and addresses of ``--host`` as subject alternative names (what a client's
  ``tls/<host>:<port>`` endpoint must name, since clients verify it).
- ``<name>.pem``, ``<name>-key.pem`` for each client of ``--client`` (default ``commander`` and
  ``observer``): the certificate's common name (CN) is ``<name>``, which is the subject the
  robot profile's access control matches (``cert_common_names``).

Private keys are written with mode 0600. It needs the ``openssl`` command (any 1.1.1 or 3.x).
Then it prints what it made and the lines of the router's and the clients' Zenoh configs.

    python tools/make_certs.py [--out certs] [--host localhost --host 127.0.0.1 --host g1.local]
                               [--client commander --client observer] [--days 365] [--force]

These are test certificates: no revocation list, no intermediate CA, one key per file on disk.
A real deployment should issue them from its own PKI (see the README, "Security: who may
command the robot").
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

DEFAULT_HOSTS = ("localhost", "127.0.0.1", "::1")
DEFAULT_CLIENTS = ("commander", "observer")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class CertError(RuntimeError):
    """openssl is missing or failed; the text names the command and its output."""


def openssl_path() -> str | None:
    """The ``openssl`` executable, or None when it is not installed."""
    return shutil.which("openssl")


def _run(args: list[str]) -> None:
    exe = openssl_path()
    if exe is None:
        raise CertError("the openssl command is not installed (apt-get install openssl)")
    proc = subprocess.run([exe, *args], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CertError(f"openssl {' '.join(args)} failed ({proc.returncode}): {proc.stderr.strip()}")


def _key(path: Path) -> None:
    _run(["genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path)])
    path.chmod(0o600)


def _san(hosts: list[str]) -> str:
    parts = []
    for h in hosts:
        try:
            ipaddress.ip_address(h)
            parts.append(f"IP:{h}")
        except ValueError:
            parts.append(f"DNS:{h}")
    return ",".join(parts)


def _sign(out: Path, name: str, cn: str, days: int, ext: str, ca: Path, ca_key: Path) -> None:
    """A key ``<name>-key.pem`` and a certificate ``<name>.pem`` (CN ``cn``) signed by the CA."""
    key, csr, crt = out / f"{name}-key.pem", out / f"{name}.csr", out / f"{name}.pem"
    _key(key)
    _run(["req", "-new", "-key", str(key), "-subj", f"/CN={cn}", "-out", str(csr)])
    with tempfile.NamedTemporaryFile("w", suffix=".ext", dir=out, delete=False) as f:
        f.write(ext)
        ext_file = f.name
    try:
        _run(["x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial",
              "-days", str(days), "-sha256", "-extfile", ext_file, "-out", str(crt)])
    finally:
        os.unlink(ext_file)
        csr.unlink(missing_ok=True)


def make_certs(out: str | Path, hosts: list[str] | tuple[str, ...] = DEFAULT_HOSTS,
               clients: list[str] | tuple[str, ...] = DEFAULT_CLIENTS, days: int = 365,
               force: bool = False) -> dict[str, Path]:
    """Make the CA, the router's certificate (SANs ``hosts``) and one client certificate per
    name in ``clients`` (CN = the name) in ``out``. Returns {name: certificate path} with
    ``"ca"`` and ``"router"`` among the names. Raises CertError (openssl missing or failing)
    and ValueError (a bad name, an existing file without ``force``)."""
    out = Path(out)
    if not hosts:
        raise ValueError("at least one --host is needed (the name clients connect to)")
    for name in clients:
        if not _NAME.match(name) or name in ("ca", "router"):
            raise ValueError(f"client name must be 1-64 chars of A-Z a-z 0-9 _ . - and not ca/router, got {name!r}")
    if days < 1:
        raise ValueError(f"--days must be >= 1, got {days}")
    out.mkdir(parents=True, exist_ok=True)
    out.chmod(0o700)
    names = ["ca", "router", *clients]
    if not force:
        existing = [str(out / f"{n}.pem") for n in names if (out / f"{n}.pem").exists()]
        if existing:
            raise ValueError(f"{', '.join(existing)} already exist(s); pass --force to overwrite")
    ca, ca_key = out / "ca.pem", out / "ca-key.pem"
    _key(ca_key)
    cnf = out / "ca.cnf"  # -extensions with a config file: works with openssl 1.1 and 3
    cnf.write_text("[req]\ndistinguished_name=dn\n[dn]\n[v3_ca]\nbasicConstraints=critical,CA:TRUE\n"
                   "keyUsage=critical,keyCertSign,cRLSign\nsubjectKeyIdentifier=hash\n")
    try:
        _run(["req", "-x509", "-new", "-key", str(ca_key), "-subj", "/CN=kpid test CA", "-days", str(days),
              "-sha256", "-config", str(cnf), "-extensions", "v3_ca", "-out", str(ca)])
    finally:
        cnf.unlink(missing_ok=True)
    made = {"ca": ca}
    _sign(out, "router", "kpid router", days,
          f"basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
          f"extendedKeyUsage=serverAuth\nsubjectAltName={_san(list(hosts))}\n", ca, ca_key)
    made["router"] = out / "router.pem"
    for name in clients:
        _sign(out, name, name, days,
              "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
              "extendedKeyUsage=clientAuth\n", ca, ca_key)
        made[name] = out / f"{name}.pem"
    (out / "ca.srl").unlink(missing_ok=True)
    return made


def client_config_text(cert_dir: str | Path, name: str, endpoint: str) -> str:
    """A client's Zenoh config (JSON5) for the certificate ``name`` in ``cert_dir``, connecting
    to ``endpoint`` (e.g. ``tls/localhost:7447``)."""
    d = Path(cert_dir).resolve()
    return (
        "{\n"
        '  mode: "client",\n'
        f'  connect: {{ endpoints: ["{endpoint}"] }},\n'
        "  scouting: { multicast: { enabled: false }, gossip: { enabled: false } },\n"
        "  transport: { link: { tls: {\n"
        f'    root_ca_certificate: "{d / "ca.pem"}",\n'
        "    enable_mtls: true,\n"
        f'    connect_certificate: "{d / f"{name}.pem"}",\n'
        f'    connect_private_key: "{d / f"{name}-key.pem"}",\n'
        "  } } },\n"
        "}\n"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="certs", help="directory to write into (default certs/)")
    ap.add_argument("--host", action="append", metavar="NAME_OR_IP",
                    help=f"a name or address clients reach the robot by (repeatable; default {', '.join(DEFAULT_HOSTS)})")
    ap.add_argument("--client", action="append", metavar="NAME",
                    help=f"a client certificate's common name (repeatable; default {', '.join(DEFAULT_CLIENTS)})")
    ap.add_argument("--days", type=int, default=365, help="validity in days (default 365)")
    ap.add_argument("--force", action="store_true", help="overwrite existing files")
    ap.add_argument("--write-client-configs", action="store_true",
                    help="also write <name>.json5, a client Zenoh config per client (for --zenoh-config)")
    ap.add_argument("--endpoint", default="tls/localhost:7447",
                    help="the router endpoint written into the client configs (default tls/localhost:7447)")
    args = ap.parse_args(argv)
    hosts = args.host or list(DEFAULT_HOSTS)
    clients = args.client or list(DEFAULT_CLIENTS)
    try:
        make_certs(args.out, hosts, clients, args.days, args.force)
    except (CertError, ValueError) as exc:
        print(f"make_certs: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out).resolve()
    print(f"made in {out}:")
    print("  ca.pem, ca-key.pem           the test CA (keep ca-key.pem off the robot)")
    print(f"  router.pem, router-key.pem   the daemon's certificate, names: {', '.join(hosts)}")
    for name in clients:
        print(f"  {name}.pem, {name}-key.pem{' ' * max(1, 20 - 2 * len(name))}client certificate, CN={name}")
    if args.write_client_configs:
        for name in clients:
            (out / f"{name}.json5").write_text(client_config_text(out, name, args.endpoint))
            print(f"  {name}.json5                 client Zenoh config (kpid … --zenoh-config {out / f'{name}.json5'})")
    print("\nthe router (configs/zenoh-robot.json5, transport.link.tls):")
    print(f'  root_ca_certificate: "{out / "ca.pem"}",')
    print(f'  listen_certificate: "{out / "router.pem"}",')
    print(f'  listen_private_key: "{out / "router-key.pem"}",')
    print("  enable_mtls: true,")
    print(f"\na client ({clients[0]}), its --zenoh-config file:")
    print(client_config_text(out, clients[0], args.endpoint), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
