"""CURVE keys for the network interface (``yor keys``): the server's keypair, client keypairs,
and the authorized client public keys the server accepts.

Layout (``keys_dir()``, the configuration directory's ``keys/``)::

    server.key            the server's public key (give it to clients)
    server.key_secret     the server's keypair (0600)
    authorized/NAME.key   public keys of the clients the server accepts

``make_client`` writes ``NAME.key`` and ``NAME.key_secret`` (0600) where asked (on the
workstation); ``authorize`` copies a client's public key into ``authorized/``, refusing a file
that holds a secret key.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import zmq.auth

from yor_host.core.errors import ConfigError, ResourceNotFoundError

__all__ = ["authorize", "make_client", "make_server"]

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def _secure(path: Path) -> None:
    os.chmod(path, 0o600)


def _make(directory: Path, name: str, force: bool) -> tuple[Path, Path]:
    if not _NAME.match(name):
        raise ConfigError([("name", f"key name {name!r} must be 1-64 letters, digits, '_', '.', "
                                    "'-' (starting with a letter or digit)")])
    directory.mkdir(parents=True, exist_ok=True)
    public, secret = directory / f"{name}.key", directory / f"{name}.key_secret"
    if not force and (public.exists() or secret.exists()):
        raise ConfigError([("name", f"{secret} already exists (use --force to replace it)")])
    old = os.umask(0o077)
    try:
        pub_s, sec_s = zmq.auth.create_certificates(str(directory), name)
    finally:
        os.umask(old)
    _secure(Path(sec_s))
    return Path(pub_s), Path(sec_s)


def make_server(keys: Path, force: bool = False) -> tuple[Path, Path]:
    """The server's keypair in ``keys`` (and an empty ``authorized/``)."""
    (keys / "authorized").mkdir(parents=True, exist_ok=True)
    return _make(keys, "server", force)


def make_client(directory: Path, name: str, force: bool = False) -> tuple[Path, Path]:
    return _make(directory, name, force)


def authorize(keys: Path, public_file: Path) -> Path:
    """Copy a client's public key into ``keys/authorized/`` (refusing secrets and non-keys)."""
    if not public_file.is_file():
        raise ResourceNotFoundError(f"no key file {public_file}")
    try:
        public, secret = zmq.auth.load_certificate(public_file)
    except (ValueError, OSError) as e:
        raise ConfigError([("file", f"{public_file} is not a CURVE key file: {e}")]) from e
    if secret is not None:
        raise ConfigError([("file", f"{public_file} holds a secret key: authorize the public "
                                    f"{public_file.stem}.key only")])
    assert public
    dst = keys / "authorized" / (public_file.stem + ".key")
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(public_file, dst)
    return dst
