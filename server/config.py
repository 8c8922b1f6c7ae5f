"""All service settings in one place, read from the environment (prefix `P3D_`) or a `.env` file.

The defaults are the embedded shape: a SQLite file, a local storage folder and an in-process
worker pool, so `p3dtrack serve` works on a laptop with nothing else installed.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="P3D_", env_file=".env", extra="ignore")

    data_dir: Path = Path("data")
    database_url: str = ""  # empty: sqlite file under data_dir
    broker_url: str = ""  # empty: the embedded thread-pool runner; redis://... : Celery
    result_backend: str = ""  # Celery result backend, empty: none (job state lives in the DB)
    storage_dir: Path | None = None  # local storage root, empty: data_dir/storage
    storage_backend: Literal["local", "s3"] = "local"
    s3_bucket: str = "p3dtrack"
    s3_endpoint_url: str | None = None
    s3_region: str = "us-east-1"
    s3_access_key_id: str | None = None
    s3_secret_access_key: str | None = None
    s3_prefix: str = ""

    embedded_workers: int = Field(2, ge=1)
    celery_queue: str = "p3dtrack"
    celery_visibility_timeout_s: int = 3600
    job_max_attempts: int = Field(3, ge=1)
    job_heartbeat_s: float = Field(10.0, gt=0)  # a running job's worker proves it is alive this often
    cors_origins: list[str] = []

    max_upload_bytes: int = 2 * 1024**3
    max_frames: int = 20000
    max_width: int = 4096
    max_height: int = 4096
    max_zip_entries: int = 100000
    max_unzipped_bytes: int = 20 * 1024**3
    max_zip_ratio: float = 200.0  # uncompressed / compressed bytes of one zip member

    @property
    def resolved_database_url(self) -> str:
        return self.database_url or f"sqlite:///{(self.data_dir / 'p3dtrack.sqlite').resolve()}"

    @property
    def resolved_storage_dir(self) -> Path:
        return (self.storage_dir or self.data_dir / "storage").resolve()

    @property
    def embedded(self) -> bool:
        """Jobs run in this process (no broker configured)."""
        return not self.broker_url


@lru_cache
def get_settings() -> Settings:
    return Settings()


class StreamSettings(BaseSettings):
    """Limits of the live-stream service (env prefix `P3D_STREAM_`)."""

    model_config = SettingsConfigDict(env_prefix="P3D_STREAM_", env_file=".env", extra="ignore")

    redis_url: str = ""  # empty: the broker URL; with neither, an in-process Redis (the embedded shape)
    key_prefix: str = "p3d:"
    queue: str = "streams"  # the Celery queue of the stream workers (GPU machines)
    max_streams: int = 16  # streams served at once, by all workers together
    queue_size: int = 4  # frames waiting per stream before the oldest is dropped
    max_queue_size: int = 64
    heartbeat_s: float = 3.0  # a worker silent this long is dead and its stream is re-dispatched
    start_timeout_s: float = 60.0  # no worker picked a stream up within this: refuse it
    resume_ttl_s: int = 600  # how long a disconnected stream may be resumed
    max_failovers: int = 3
    flush_frames: int = 50  # saved runs: write track boxes to the database every this many frames
    key_check_s: float = 5.0  # an open stream's API key is checked again this often: a revoked key ends it
    torch_threads: int = 1  # CPU threads per model call: the streams are the parallelism (0: torch's default)

    @property
    def resolved_redis_url(self) -> str:
        """"" when there is no Redis server to use."""
        return self.redis_url or get_settings().broker_url


@lru_cache
def stream_settings() -> StreamSettings:
    return StreamSettings()
