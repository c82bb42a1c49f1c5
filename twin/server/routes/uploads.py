"""Size limits on uploads: the declared length first, then the bytes really copied."""

from __future__ import annotations

from pathlib import Path

from fastapi import HTTPException, Request

CHUNK = 1 << 20
FORM_OVERHEAD_BYTES = 64 * 1024  # multipart boundaries and headers around the file


def too_large(limit: int) -> HTTPException:
    return HTTPException(413, f"upload larger than {limit} bytes (config [http] "
                              f"max_upload_bytes)")


def check_declared_size(request: Request, limit: int) -> None:
    """Refuse before reading when Content-Length already says it is too big."""
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > limit + FORM_OVERHEAD_BYTES:
        raise too_large(limit)


async def chunks(upload):
    while chunk := await upload.read(CHUNK):
        yield chunk


async def copy_limited(upload, path: Path, limit: int, name: str | None) -> int:
    """Copy an UploadFile to ``path``; 413 past ``limit`` bytes."""
    size = 0
    with open(path, "wb") as fh:
        async for chunk in chunks(upload):
            size += len(chunk)
            if size > limit:
                raise too_large(limit)
            fh.write(chunk)
    return size
