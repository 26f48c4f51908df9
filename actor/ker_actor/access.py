"""How an actor proves itself to servers started with ``--token-file`` (and verifies them
over TLS with ``--tls-ca``), the Python side of ``runtime/src/access.rs``: the token goes in
every call's ``authorization: Bearer <token>`` header; an address is dialled over TLS when a
CA is given."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import grpc

_TOKEN_RULE = "the token must be printable ASCII without spaces (it travels in a header)"


def _printable(token: str) -> bool:
    return all(33 <= ord(c) <= 126 for c in token)


class AccessError(ValueError):
    """A token or CA file that cannot be used; the message names the flag."""


class AccessRefused(PermissionError):
    """A server answered UNAUTHENTICATED: the token is missing or wrong."""


@dataclass(frozen=True)
class Access:
    token: str | None = None
    # PEM bytes of the CA that signed the servers' certificates; None: plain text.
    ca: bytes | None = None

    @classmethod
    def from_files(cls, token_file: str | None, tls_ca: str | None) -> Access:
        token = ca = None
        if token_file:
            try:
                token = Path(token_file).read_text().strip()
            except OSError as e:
                raise AccessError(f"cannot read --token-file {token_file}: {e.strerror}") from None
            if not token:
                raise AccessError(f"--token-file {token_file} is empty; put the shared token in it")
            if not _printable(token):
                raise AccessError(f"--token-file {token_file}: {_TOKEN_RULE}")
        if tls_ca:
            try:
                ca = Path(tls_ca).read_bytes()
            except OSError as e:
                raise AccessError(f"cannot read --tls-ca {tls_ca}: {e.strerror}") from None
        return cls(token, ca)

    @classmethod
    def of(cls, token: str | None, tls_ca: str | Path | bytes | None) -> Access:
        """From values in code (:class:`ker_actor.ReplayClient`): the token itself, and the
        CA as PEM bytes or a file's path."""
        if token is not None and not (token and _printable(token)):
            raise AccessError(f"token: {_TOKEN_RULE}")
        if isinstance(tls_ca, (str, Path)):
            path = Path(tls_ca)
            try:
                tls_ca = path.read_bytes()
            except OSError as e:
                raise AccessError(f"tls_ca: cannot read {path}: {e.strerror}") from None
        return cls(token, tls_ca)

    def channel(self, address: str) -> grpc.Channel:
        if self.ca is not None:
            return grpc.secure_channel(
                address, grpc.ssl_channel_credentials(root_certificates=self.ca)
            )
        return grpc.insecure_channel(address)

    @property
    def metadata(self) -> tuple[tuple[str, str], ...]:
        return (("authorization", f"Bearer {self.token}"),) if self.token else ()


# No token, plain text: the default of everything that dials a server (loopback).
PLAIN = Access()
