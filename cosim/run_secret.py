"""A distributed run's credentials: the per-run secret and the certificates of mutual TLS.

Index: `SECRET_ENV`, `SECRET_FILE_ENV`, `TLS_ENV`; the secret: `new_secret`,
`write_secret_file`, `read_secret_file`, `run_secret`, `use_secret_file`; a process's
credentials: `session_credentials`, `child_environment`, `remote_node_args`; Zenoh's
side: `zenoh_password`, `usrpwd_dictionary`; TLS: `make_certificates`, `check_tls_dir`,
`use_tls_dir`.

Every Zenoh session of a lockstep or realtime run authenticates with Zenoh's
user/password extension (``transport/auth/usrpwd``): a peer that does not
present the run's password is refused before any message of it is routed. The
password is derived from the run's secret (`zenoh_password`), 32 random bytes
that appear on no command line: `cosim run` makes one per run (or takes the one
in `SECRET_ENV`, or ``--secret-file``) and hands it to the ``cosim node``
processes it spawns in their environment; a node started by hand on another
host is given the same file (``cosim secret new FILE``, mode 0600, copied to the
host) with ``--secret-file FILE``. Zenoh reads its dictionary of accepted
passwords from a file: `usrpwd_dictionary` writes it 0600 in a private
temporary folder and removes it as soon as the session is open.

Between hosts the links can also be mutual TLS with Zenoh's own configuration
(``transport/link/tls``): `make_certificates` (``cosim certs make DIR``) writes a
run's certificate authority and one certificate and key that every host of the
run presents and checks against that authority (docs/distributed.md, Security).
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import hmac
import ipaddress
import os
import re
import secrets
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import CosimError

__all__ = ["SECRET_ENV", "SECRET_FILE_ENV", "TLS_ENV", "TLS_FILES", "new_secret", "write_secret_file",
           "read_secret_file", "run_secret", "use_secret_file", "use_tls_dir", "session_credentials",
           "child_environment", "remote_node_args", "zenoh_password", "usrpwd_dictionary", "make_certificates",
           "check_tls_dir"]

#: The environment variable that carries a run's secret to its processes.
SECRET_ENV = "COSIM_RUN_SECRET"
#: The secret file ``--secret-file`` gave this process (named in the command printed for another host).
SECRET_FILE_ENV = "COSIM_RUN_SECRET_FILE"
#: The environment variable naming the folder of `make_certificates` (mutual TLS), if any.
TLS_ENV = "COSIM_TLS_DIR"
#: The Zenoh user name every process of a run presents (the password is the secret's).
ZENOH_USER = "cosim"
#: The files `make_certificates` writes: the authority, the certificate and its key.
TLS_FILES = ("ca.pem", "cert.pem", "key.pem")

_SECRET = re.compile(r"[0-9a-f]{64}")


def new_secret() -> str:
    """Return a new run secret: 32 random bytes (`secrets.token_hex`), 64 hex digits."""
    return secrets.token_hex(32)


def _check_secret(text: str, *, where: str) -> str:
    secret = text.strip()
    if not _SECRET.fullmatch(secret):
        raise CosimError("not a cosim run secret (64 lowercase hex digits)", where=where,
                         fix="make one with `cosim secret new FILE` and pass --secret-file FILE")
    return secret


def write_secret_file(path: str | os.PathLike) -> str:
    """Write a new secret to ``path``, created with mode 0600 (never overwritten); return it."""
    secret = new_secret()
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise CosimError("the file exists", where=str(path),
                         fix="give a new file name (a run's secret is never overwritten)") from None
    except OSError as exc:
        raise CosimError(f"cannot create the file: {exc.strerror}", where=str(path),
                         fix="give a path in a folder you can write") from None
    with os.fdopen(fd, "w") as f:
        f.write(secret + "\n")
    return secret


def read_secret_file(path: str | os.PathLike) -> str:
    """Return the secret in ``path``; refuse a file that others than its owner may read.

    Raises
    ------
    CosimError
        The file is missing, readable by group or others, or holds no secret.
    """
    try:
        mode = os.stat(path).st_mode
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise CosimError(f"the secret file is readable by others (mode {stat.S_IMODE(mode):04o})",
                             where=str(path), fix=f"chmod 600 {path}")
        with open(path, "rb") as f:
            raw = f.read(4096)
    except OSError as exc:
        raise CosimError(f"cannot read the secret file: {exc.strerror}", where=str(path),
                         fix="make one with `cosim secret new FILE` (and copy it to every host of the run)") from None
    try:
        return _check_secret(raw.decode("ascii"), where=str(path))
    except UnicodeDecodeError:
        return _check_secret("", where=str(path))


def run_secret(*, create: bool, environ: dict | None = None) -> str:
    """The run's secret: `SECRET_ENV`'s value, or a new one if ``create`` (the orchestrator).

    Raises
    ------
    CosimError
        ``create`` is False and the environment holds no secret (a node started by hand
        without ``--secret-file``), or the variable holds no valid secret.
    """
    environ = os.environ if environ is None else environ
    value = environ.get(SECRET_ENV)
    if value:
        return _check_secret(value, where=f"the environment variable {SECRET_ENV}")
    if create:
        return new_secret()
    raise CosimError("this node has no run secret: every process of a run authenticates with it",
                     where=f"--secret-file / {SECRET_ENV}",
                     fix="pass the orchestrator's secret file with --secret-file FILE (cosim secret new FILE, "
                         "then cosim run --secret-file FILE, and copy FILE to this host)")


def use_secret_file(path: str | os.PathLike) -> str:
    """Make ``path``'s secret this process's (``--secret-file``): in `SECRET_ENV`, for its children too.

    The path is kept in `SECRET_FILE_ENV`, so the command `cosim run` prints for a
    node on another host names the same file (`remote_node_args`).
    """
    secret = read_secret_file(path)
    os.environ[SECRET_ENV] = secret
    os.environ[SECRET_FILE_ENV] = os.fspath(path)
    return secret


def use_tls_dir(folder: str | os.PathLike) -> Path:
    """Make ``folder``'s certificates this process's (``--tls DIR``), in `TLS_ENV`, for its children too."""
    checked = check_tls_dir(folder)
    os.environ[TLS_ENV] = os.fspath(folder)
    return checked


def session_credentials(*, create: bool, environ: dict | None = None) -> dict:
    """The keyword arguments of `cosim.transport.open_session` for one process of a run.

    ``{"secret": run_secret(create=create), "tls_dir": <TLS_ENV's folder or None>}``.
    """
    environ = os.environ if environ is None else environ
    tls = environ.get(TLS_ENV)
    return {"secret": run_secret(create=create, environ=environ), "tls_dir": str(check_tls_dir(tls)) if tls else None}


def child_environment(credentials: dict) -> dict:
    """The environment of a ``cosim node`` the orchestrator spawns: its own, with the run's secret."""
    env = dict(os.environ)
    env[SECRET_ENV] = credentials["secret"]
    if credentials.get("tls_dir"):
        env[TLS_ENV] = credentials["tls_dir"]
    return env


def remote_node_args(*, remote: Iterable[str] = ()) -> list[str]:
    """The options that give a node started by hand on another host this run's credentials.

    ``--secret-file FILE`` (the file ``cosim run --secret-file`` was given: copy it to
    that host) and ``--tls DIR``, if given. Without a secret file or `SECRET_ENV` no
    other host can join: a `CosimError` says how to make one.
    """
    if not os.environ.get(SECRET_ENV):
        raise CosimError(f"--remote {', '.join(remote)}: a node on another host needs the run's secret",
                         fix="make one with `cosim secret new run.secret`, pass --secret-file run.secret to cosim "
                             "run, and copy run.secret (mode 0600) to the other host")
    args = []
    if os.environ.get(SECRET_FILE_ENV):
        args += ["--secret-file", os.environ[SECRET_FILE_ENV]]
    if os.environ.get(TLS_ENV):
        args += ["--tls", os.environ[TLS_ENV]]
    return args


def zenoh_password(secret: str) -> str:
    """The Zenoh password of a run: HMAC-SHA256 of a fixed label under its secret, hex.

    Zenoh's user/password exchange sends no password in clear (it answers a
    nonce), but the dictionary file holds it; deriving it keeps the secret
    itself out of that file.
    """
    return hmac.new(secret.encode(), b"cosim zenoh usrpwd v1", hashlib.sha256).hexdigest()


@contextlib.contextmanager
def usrpwd_dictionary(secret: str) -> Iterator[str]:
    """A Zenoh ``dictionary_file`` holding the run's one user, in a private folder, while it is in use.

    Yields the file's path: mode 0600 in a folder of mode 0700 (`tempfile.mkdtemp`);
    both are removed on exit (Zenoh reads the file when the session opens).
    """
    folder = tempfile.mkdtemp(prefix="cosim-auth-")
    try:
        path = os.path.join(folder, "usrpwd")
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(f"{ZENOH_USER}:{zenoh_password(secret)}\n")
        yield path
    finally:
        shutil.rmtree(folder, ignore_errors=True)


# ------------------------------------------------------------------------ certificates

def make_certificates(folder: str | os.PathLike, *, hosts: Iterable[str] = (), days: int = 30) -> list[Path]:
    """Write a run's certificate authority and the certificate every host presents (mutual TLS).

    Parameters
    ----------
    folder : path
        Created if missing (mode 0700); must not hold the files already.
    hosts : iterable of str
        The addresses and names the hosts are reached at (each becomes a subject
        alternative name: an IP address or a DNS name); ``127.0.0.1`` and
        ``localhost`` are always added.
    days : int
        Validity, days.

    Returns
    -------
    list of Path
        ``ca.pem`` (the authority: every host checks its peers against it),
        ``cert.pem`` and ``key.pem`` (mode 0600), made with the ``cryptography``
        package: ECDSA P-256 keys, SHA-256 signatures; the certificate is valid for
        TLS server and client authentication, so every host both listens and
        connects with it. The authority's own key is not kept: nobody can sign
        another certificate for this run.
    """
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError:
        raise CosimError("making certificates needs the cryptography package",
                         fix="pip install 'cosim[tls]' (or pip install cryptography)") from None
    if isinstance(days, bool) or not isinstance(days, int) or not 1 <= days <= 3650:
        raise CosimError(f"--days {days!r}: a validity of 1 to 3650 days", fix="e.g. --days 30 (the default)")
    names: list[x509.GeneralName] = []
    for host in dict.fromkeys([*hosts, "127.0.0.1", "localhost"]):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            if not re.fullmatch(r"[A-Za-z0-9.-]+", host):
                raise CosimError(f"--host {host!r} is neither an IP address nor a host name",
                                 fix="give the address or name the other hosts reach this one at, "
                                     "e.g. --host 10.0.0.2") from None
            names.append(x509.DNSName(host))
    folder = Path(folder)
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise CosimError(f"cannot make the folder: {exc.strerror}", where=str(folder),
                         fix="give a folder you can write") from None
    paths = [folder / name for name in TLS_FILES]
    if existing := [str(p) for p in paths if p.exists()]:
        raise CosimError("the folder already holds certificates", where=", ".join(existing),
                         fix="give an empty folder (a run's certificates are never overwritten)")
    now = datetime.datetime.now(datetime.timezone.utc)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"cosim run CA {secrets.token_hex(4)}")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(start).not_valid_after(end)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                       data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                       crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "cosim run host")]))
            .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    pem = serialization.Encoding.PEM
    contents = [ca.public_bytes(pem), cert.public_bytes(pem),
                key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())]
    for path, data in zip(paths, contents):
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
    return paths


def check_tls_dir(folder: str | os.PathLike) -> Path:
    """Return ``folder`` if it holds `TLS_FILES` with a key only its owner reads; else raise CosimError."""
    folder = Path(folder)
    missing = [name for name in TLS_FILES if not (folder / name).is_file()]
    if missing:
        raise CosimError(f"no {', '.join(missing)} in the certificate folder", where=str(folder),
                         fix="make the run's certificates with `cosim certs make DIR --host <address>` and copy "
                             "DIR to every host")
    mode = (folder / "key.pem").stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise CosimError(f"the private key is readable by others (mode {stat.S_IMODE(mode):04o})",
                         where=str(folder / "key.pem"), fix=f"chmod 600 {folder / 'key.pem'}")
    _check_tls_files(folder)
    return folder


#: a PEM file of a run's certificates is a few hundred bytes; more than this is not one
_TLS_FILE_MAX_BYTES = 1 << 20


def _check_tls_files(folder: Path) -> None:
    """Raise a CosimError naming the file unless ``ca.pem`` and ``cert.pem`` are PEM certificates,
    ``key.pem`` an unencrypted PEM private key of ``cert.pem``, ``cert.pem`` issued by ``ca.pem``
    and both valid now (before, Zenoh refused such a folder with its own text and a Rust source
    path, and the fix named the endpoints). Without the ``cryptography`` package (the ``tls``
    extra) only Zenoh checks them."""
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import serialization
    except ImportError:
        return
    again = ("make the run's certificates again with `cosim certs make DIR --host <address>` and copy DIR "
             "to every host (all hosts of a run use the same folder)")
    data = {}
    for name in TLS_FILES:
        path = folder / name
        try:
            with open(path, "rb") as f:
                data[name] = f.read(_TLS_FILE_MAX_BYTES + 1)
        except OSError as exc:
            raise CosimError(f"cannot read {name}: {exc.strerror}", where=str(path), fix=again) from None
        if len(data[name]) > _TLS_FILE_MAX_BYTES:
            raise CosimError(f"{name} is over {_TLS_FILE_MAX_BYTES >> 20} MiB: not a run's PEM file",
                             where=str(path), fix=again)

    def load(name, what, parse):
        try:
            return parse(data[name])
        except (ValueError, TypeError, UnsupportedAlgorithm):     # cryptography's reason is about its parser
            raise CosimError(f"{name} is not {what}", where=str(folder / name), fix=again) from None

    from cryptography.exceptions import InvalidSignature, UnsupportedAlgorithm

    ca = load("ca.pem", "a PEM certificate", x509.load_pem_x509_certificate)
    cert = load("cert.pem", "a PEM certificate", x509.load_pem_x509_certificate)
    key = load("key.pem", "an unencrypted PEM private key",
               lambda b: serialization.load_pem_private_key(b, password=None))
    public = serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
    if key.public_key().public_bytes(*public) != cert.public_key().public_bytes(*public):
        raise CosimError("key.pem is not the key of cert.pem (one of them is another run's)", where=str(folder),
                         fix=again)
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature, UnsupportedAlgorithm):
        raise CosimError("cert.pem was not issued by ca.pem (one of them is another run's)", where=str(folder),
                         fix=again) from None
    now = datetime.datetime.now(datetime.timezone.utc)
    for name, c in (("ca.pem", ca), ("cert.pem", cert)):
        if now > c.not_valid_after_utc:
            raise CosimError(f"{name} expired on {c.not_valid_after_utc:%Y-%m-%d %H:%M} UTC", where=str(folder / name),
                             fix=again)
        if now < c.not_valid_before_utc:
            raise CosimError(f"{name} is valid only from {c.not_valid_before_utc:%Y-%m-%d %H:%M} UTC (is this "
                             "host's clock right?)", where=str(folder / name), fix=again)
