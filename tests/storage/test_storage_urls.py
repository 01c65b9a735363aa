"""URL parsing and the error mapping of edgedrive.storage (no server needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from edgedrive.storage.urls import (
    StorageError,
    is_remote,
    local_path,
    remote,
    scheme_of,
    storage_errors,
)


def test_schemes_and_local_paths() -> None:
    assert scheme_of("S3://b/k") == "s3" and scheme_of("runs/ds") is None
    assert is_remote("s3://b/k") and is_remote("gs://b/k") and not is_remote("file:///x")
    assert not is_remote("runs/ds") and not is_remote(None)
    assert local_path("file:///data/ds") == Path("/data/ds")
    assert local_path("file://localhost/data/ds") == Path("/data/ds")
    assert local_path("runs/ds") == Path("runs/ds")
    with pytest.raises(StorageError, match="absolute path"):
        local_path("file://data/ds")
    with pytest.raises(StorageError, match="unknown URL scheme 'ftp'"):
        local_path("ftp://host/x")


@pytest.mark.parametrize("url", ["s3://", "s3:///key", "gs://b//k"])
def test_malformed_urls_are_refused(url: str) -> None:
    with pytest.raises(StorageError, match="expected"):
        remote(url)


def test_errors_name_the_url_and_never_the_secret() -> None:
    secret = "wJalrXUtnFEMI-K7MDENG-bPxRfiCYEXAMPLEKEY"
    err_ctx = storage_errors("s3://b/k", "reading")
    with pytest.raises(StorageError, match="s3://b/k: reading: access denied"), err_ctx:
        raise PermissionError(f"Forbidden (signature with {secret})")
    with pytest.raises(StorageError) as err, storage_errors("s3://b/k", "reading"):
        raise PermissionError(secret)
    assert secret not in str(err.value)
    err_ctx = storage_errors("s3://b/k", "reading")
    with pytest.raises(StorageError, match="bucket 'b' does not exist"), err_ctx:
        raise FileNotFoundError("The specified bucket does not exist")
    err_ctx = storage_errors("s3://b/k", "uploading")
    with pytest.raises(StorageError, match="connection failed"), err_ctx:
        raise ConnectionRefusedError("Could not connect to the endpoint URL")
    with pytest.raises(KeyError), storage_errors("s3://b/k", "reading"):  # a bug stays a bug
        raise KeyError("x")


@pytest.mark.parametrize(
    ("url", "secret", "why"),
    [
        ("s3://AKIAXXXX:wJalrSECRET@bkt/run1", "wJalrSECRET", "credentials in it"),
        ("gs://user:pa55word@bkt/run1", "pa55word", "credentials in it"),
        ("s3://bkt/run1?aws_secret_access_key=wJalrSECRET", "wJalrSECRET", "in its query"),
        ("s3://bkt/run1?X-Amz-Signature=abc123", "abc123", "in its query"),
    ],
)
def test_credentials_in_a_url_are_refused_and_masked(url: str, secret: str, why: str) -> None:
    with pytest.raises(StorageError, match=why) as info:
        remote(url)
    msg = str(info.value)
    assert secret not in msg and "****" in msg and "AWS_PROFILE" in msg


@pytest.mark.parametrize(
    ("url", "part"),
    [("s3://bkt/run1?versionId=1", "a query string (?versionId=1)"), ("gs://bkt/a#b", "(#b)")],
)
def test_a_query_or_fragment_is_refused_not_made_part_of_the_key(url: str, part: str) -> None:
    with pytest.raises(StorageError, match="remove it") as info:
        remote(url)
    assert part in str(info.value)


def test_redact_masks_userinfo_and_secret_parameters_only() -> None:
    from edgedrive.storage.urls import redact

    text = "copy s3://K:S@bkt/x?token=T&part=2 and gs://bkt/y?aws_access_key_id=A to /tmp/k@z"
    assert redact(text) == (
        "copy s3://****@bkt/x?token=****&part=2 and gs://bkt/y?aws_access_key_id=**** to /tmp/k@z"
    )


def test_the_cli_never_prints_a_credential(tmp_path, capsys) -> None:
    from edgedrive.cli import main

    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "a.txt").write_text("x")
    url = "s3://AKIAKEY:TOPSECRET@bkt/run1"
    assert main(["storage", "push", str(tmp_path / "d"), url]) == 1
    err = capsys.readouterr().err
    assert "TOPSECRET" not in err and "AKIAKEY" not in err and "s3://****@bkt/run1" in err
    assert err.count("\n") == 1
    url = "s3://bkt/run1?versionId=1"
    assert main(["storage", "push", str(tmp_path / "d"), url]) == 1
    assert "query string" in capsys.readouterr().err
