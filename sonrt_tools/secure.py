"""Credentials and access control for one cell's Zenoh bus (`sonrt secure init`, `sonrt up --secure`).

`init` writes, into one folder, readable by its owner only:
- `credentials.txt`: the router's dictionary, a user and password per service and one `operator`;
- `router.json5`: the router's config: user-password authentication against that dictionary, and the
  access control of schemas/access.py (default deny), which the router enforces;
- `<user>.json5`: each service's and the operator's client config (its user and password);
- `ca.pem`, `router.pem`, `router.key`: a certificate authority of the cell's own and the router's TLS
  certificate (for `router`, `localhost`, 127.0.0.1, ::1 and the hosts given), which every client config
  trusts. A router listening on `tls/...` uses them; on `tcp/...` (loopback) they are unused.
A process uses one with `SONRT_ZENOH_CONFIG=<folder>/<user>.json5` (the router: `sonrt router --config
<folder>/router.json5`). The dictionary path is relative to the router's config, so the folder can be
mounted anywhere (a container).
"""

from __future__ import annotations

import ipaddress
import json
import os
import secrets
from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING

from schemas.access import RIGHTS, Rights, keys_of
from schemas.interface import Role
from schemas.keys import ANY_CELL, FLEET_API_TOKEN, Keys, pool_stats
from schemas.settings import SONRT_HOME
from sonrt_tools.runner import DRIVERS, ROLES_OF, SERVICES, SHARED_SERVICES
from sonrt_tools.runner import FLEET_API as FLEET_USER

if TYPE_CHECKING:
    from cryptography import x509

OPERATOR = Role.OPERATOR.value
USERS = (*SERVICES, *DRIVERS, FLEET_USER, OPERATOR)  # one user per process: its rights are its roles'
ROUTER_USER = "router"
DICTIONARY = "credentials.txt"
ROUTER_CONFIG = "router.json5"
CA_CERTIFICATE, ROUTER_CERTIFICATE, ROUTER_KEY = "ca.pem", "router.pem", "router.key"
DEFAULT_HOSTS = ("router", "localhost", "127.0.0.1", "::1")  # compose's router, and this host
CERTIFICATE_DAYS = 825
ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


def default_dir(cell: str) -> Path:
    return SONRT_HOME / "secure" / cell


def client_config(folder: Path, user: str) -> Path:
    return folder / f"{user}.json5"


def access_control(keys: Keys, others: Sequence[str] = ()) -> dict:
    """The router's ACL for the cell (and the `others` of its fleet): each process may do only what the
    roles it fills may (schemas/access.py), the operator anything in the cells, nobody anything else.
    Each right is two flows at the router: what the service sends
    (ingress) and what the router may hand it (egress: data for its subscribers, queries for its
    queryables, replies to its queries, and the declarations that tell a publisher someone listens)."""
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []

    def allow(owner: list[str], rule_id: str, flow: str, messages: list[str], exprs: list[str]) -> None:
        if exprs:
            rules.append(
                {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": exprs}
            )
            owner.append(rule_id)

    cells = [keys, *(Keys(cell) for cell in others)]
    for name, roles in ROLES_OF.items():
        rights = Rights()
        for role in roles:
            rights |= RIGHTS[role]
        ids: list[str] = []
        published, subscribed, served, asked, tokens, watched = _key_exprs(name, rights, cells)
        allow(ids, f"{name} publishes", "ingress", ["put", "delete"], published)
        allow(ids, f"{name} learns its subscribers", "egress", ["declare_subscriber"], published)
        allow(ids, f"{name} subscribes", "ingress", ["declare_subscriber"], subscribed)
        allow(ids, f"{name} receives", "egress", ["put", "delete"], subscribed)
        allow(ids, f"{name} serves", "ingress", ["declare_queryable", "reply"], served)
        allow(ids, f"{name} is asked", "egress", ["query"], served)
        allow(ids, f"{name} asks", "ingress", ["query"], asked)
        allow(ids, f"{name} is answered", "egress", ["reply", "declare_queryable"], asked)
        allow(ids, f"{name} is alive", "ingress", ["liveliness_token"], tokens)
        allow(ids, f"{name} watches", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], watched)
        allow(ids, f"{name} sees who is alive", "egress", ["liveliness_token", "reply"], watched)
        subjects.append({"id": name, "usernames": [name]})
        policies.append({"rules": ids, "subjects": [name]})
    operator_rules: list[str] = []
    for flow in ("ingress", "egress"):
        allow(
            operator_rules,
            f"operator {flow}",
            flow,
            ALL_MESSAGES,
            [*(f"sonrt/{k.cell}/**" for k in cells), "sonrt/@fleet/**", "sonrt/@pool/**"],
        )
    subjects.append({"id": OPERATOR, "usernames": [OPERATOR]})
    policies.append({"rules": operator_rules, "subjects": [OPERATOR]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _key_exprs(name: str, rights: Rights, cells: list[Keys]) -> tuple[list[str], ...]:
    """The key expressions of `name`'s rights over `cells`: what it publishes, subscribes to, serves and
    asks, its liveliness tokens and those it watches."""
    # A shared service (and the fleet API) serves every cell, in one declaration with the cell a
    # wildcard: its rights span the cells. A cell's own services' stay within the cells listed (one
    # user per service: in a fleet, one cell's arm could speak for another's; docs/security.md).
    shared = name in SHARED_SERVICES or name == FLEET_USER
    scopes = [Keys(ANY_CELL)] if shared else cells

    def over(names: tuple[str, ...]) -> list[str]:
        return [key for scope in scopes for key in keys_of(scope, names)]

    published, subscribed, served, asked = (
        over(rights.publishes),
        over(rights.subscribes),
        over(rights.serves),
        over(rights.asks),
    )
    if name in SHARED_SERVICES:
        served.append(pool_stats(name, ANY_CELL))
    tokens = (
        [FLEET_API_TOKEN] if name == FLEET_USER else [scope.alive(role) for scope in scopes for role in ROLES_OF[name]]
    )
    watched = [scope.alive_any for scope in scopes]
    return published, subscribed, served, asked, tokens, watched


def certificates(cell: str, hosts: Sequence[str]) -> dict[str, str]:
    """A CA of the cell's own and the router's certificate for `hosts` (names and IP addresses), signed by
    it: {file name: PEM}. EC P-256 keys; the CA's key is not kept (a new router certificate is a new set)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.now(UTC)
    ca_key, router_key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"sonrt {cell} bus CA")])

    def valid(builder: x509.CertificateBuilder) -> x509.CertificateBuilder:
        return (
            builder.serial_number(x509.random_serial_number())
            .not_valid_before(now - timedelta(minutes=5))
            .not_valid_after(now + timedelta(days=CERTIFICATE_DAYS))
        )

    ca = (
        valid(x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key()))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_ca_usage(), critical=True)
        .sign(ca_key, hashes.SHA256())
    )

    router = (
        valid(
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "router")]))
            .issuer_name(ca_name)
        )
        .public_key(router_key.public_key())
        .add_extension(x509.SubjectAlternativeName([_host_name(h) for h in dict.fromkeys(hosts)]), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    pem = serialization.Encoding.PEM
    return {
        CA_CERTIFICATE: ca.public_bytes(pem).decode(),
        ROUTER_CERTIFICATE: router.public_bytes(pem).decode(),
        ROUTER_KEY: router_key.private_bytes(
            pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        ).decode(),
    }


def _host_name(host: str) -> x509.GeneralName:
    """A subject alternative name: an IP address, or else a DNS name."""
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _ca_usage() -> x509.KeyUsage:
    """What the CA's key may do: sign certificates (and CRLs, and digital signatures), nothing else."""
    from cryptography import x509

    return x509.KeyUsage(
        digital_signature=True,
        key_cert_sign=True,
        crl_sign=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        encipher_only=False,
        decipher_only=False,
    )


def _write_private(path: Path, text: str) -> None:
    """Write `text` to `path`, readable and writable by its owner only, from its first byte."""
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(text)


def init(
    folder: Path, cell: str, force: bool = False, hosts: Sequence[str] = (), others: Sequence[str] = ()
) -> list[Path]:
    """Write the cell's credentials, certificates and configs into `folder`; the files written. An existing
    set is kept (FileExistsError) unless `force`, which makes new ones (every process must restart with
    them). `hosts`: names and addresses the router is reached at, besides DEFAULT_HOSTS. `others`: the
    other cells of a fleet on the same router."""
    folder = Path(folder)
    if (folder / ROUTER_CONFIG).exists() and not force:
        raise FileExistsError(f"{folder / ROUTER_CONFIG} exists: --force makes new credentials")
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)
    passwords = {user: secrets.token_urlsafe(24) for user in (*USERS, ROUTER_USER)}
    written = [folder / DICTIONARY, folder / ROUTER_CONFIG]
    _write_private(written[0], "".join(f"{user}:{passwords[user]}\n" for user in USERS))
    router = {
        "transport": {
            "auth": {
                "usrpwd": {"user": ROUTER_USER, "password": passwords[ROUTER_USER], "dictionary_file": DICTIONARY}
            },
            "link": {"tls": {"listen_certificate": ROUTER_CERTIFICATE, "listen_private_key": ROUTER_KEY}},
        },
        "access_control": access_control(Keys(cell), others),
    }
    _write_private(written[1], json.dumps(router, indent=2) + "\n")
    for user in USERS:
        path = client_config(folder, user)
        client = {
            "transport": {
                "auth": {"usrpwd": {"user": user, "password": passwords[user]}},
                "link": {"tls": {"root_ca_certificate": CA_CERTIFICATE}},
            }
        }
        _write_private(path, json.dumps(client, indent=2) + "\n")
        written.append(path)
    for name, pem in certificates(cell, (*DEFAULT_HOSTS, *hosts)).items():
        _write_private(folder / name, pem)
        written.append(folder / name)
    return written


def ensure(folder: Path, cell: str, others: Sequence[str] = ()) -> bool:
    """The cell's (or the fleet's) credentials in `folder`, made if missing; True if they were made now."""
    if (folder / ROUTER_CONFIG).exists():
        return False
    init(folder, cell, others=others)
    return True


def missing_cells(folder: Path, cells: Sequence[str]) -> list[str]:
    """Those of `cells` the access control in `folder` does not cover (made for fewer cells)."""
    try:
        acl = json.loads((folder / ROUTER_CONFIG).read_text())["access_control"]
    except (OSError, ValueError, KeyError):
        return list(cells)
    covered = {expr for rule in acl["rules"] if rule["id"].startswith("operator") for expr in rule["key_exprs"]}
    return [cell for cell in cells if f"sonrt/{cell}/**" not in covered]
