"""The bucket pass's helpers in a local build: the read-ahead and the node-file flusher.

Real files, real threads: the reader must hand each build its own bucket's records whatever
order the builds start in, and the flusher must report a file it could not sync (on close, where
the build fails with it) or, after another error, stay silent so that error is the one reported.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.loader.build.tasks import BucketJob, BucketReader, FileFlusher, InputSpec, fragment_path

DTYPE = np.dtype([("X", "<i4"), ("Y", "<i4"), ("Z", "<i4")])


def _jobs(spill, buckets=5, blocks=3):
    jobs = []
    for b in range(buckets):
        counts = []
        for k in range(blocks):
            n = 10 + b + k
            rec = np.zeros(n, DTYPE)
            rec["X"], rec["Y"], rec["Z"] = b, k, np.arange(n)
            rec.tofile(fragment_path(str(spill), k, b))
            counts.append(n)
        jobs.append(
            BucketJob(
                b, str(spill), np.arange(blocks, dtype=np.int32), np.array(counts), DTYPE, InputSpec(()), 4, 2, ""
            )
        )
    return jobs


@pytest.mark.parametrize("ahead", [1, 3])
def test_the_reader_hands_each_build_its_own_bucket_in_any_order(tmp_path, ahead):
    jobs = _jobs(tmp_path)
    reader = BucketReader(jobs, ahead)
    try:
        for job in [jobs[1], jobs[0], jobs[4], jobs[2], jobs[3]]:  # out of the read order too
            raw = reader.take(job)
            assert len(raw) == job.counts.sum() and set(raw["X"].tolist()) == {job.bucket}
            assert raw["Y"].tolist() == sum(([k] * int(n) for k, n in enumerate(job.counts)), [])
    finally:
        reader.close()


def test_the_flusher_syncs_files_and_reports_one_it_could_not(tmp_path):
    good = tmp_path / "b0000.arrow"
    good.write_bytes(b"x" * 100_000)
    flusher = FileFlusher()
    flusher.retire(str(good))
    flusher.close()
    assert good.read_bytes() == b"x" * 100_000  # synced and dropped from the cache, not changed

    flusher = FileFlusher()
    flusher.retire(str(tmp_path / "gone.arrow"))
    with pytest.raises(FileNotFoundError):
        flusher.close()

    flusher = FileFlusher()
    flusher.retire(str(tmp_path / "gone.arrow"))
    flusher.close(check=False)  # after the build's own error: that one is reported, not this
