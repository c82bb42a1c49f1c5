"""Size limits on uploads: the declared length before reading (the bytes really copied
are counted by :func:`twin.server.recordings.write_limited`)."""

from __future__ import annotations

from fastapi import HTTPException, Request

FORM_OVERHEAD_BYTES = 64 * 1024  # multipart boundaries and headers around the file


def too_large(limit: int) -> HTTPException:
    return HTTPException(413, f"upload larger than {limit} bytes (config [http] "
                              f"max_upload_bytes)")


def check_declared_size(request: Request, limit: int) -> None:
    """Refuse before reading when Content-Length already says it is too big."""
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > limit + FORM_OVERHEAD_BYTES:
        raise too_large(limit)
