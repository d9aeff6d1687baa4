"""Fleet reprocessing: many recordings through the replay path, over Ray (``auv-edge batch``).

    plan.py      pure core: a recording's frames cut at MCAP chunk boundaries into ranges,
                 digests of each range's input bytes and of the config
    manifest.py  the job's record (JSON, written atomically): which range is done, with
                 which input and config digest, where its output is
    work.py      RangeWorker: one pipeline (ONNX sessions, matcher) kept across ranges; a
                 range is a replay of its frames into a temporary folder renamed when complete
    ray_exec.py  the executor adapter, the only place ray is imported (lazily): one Ray actor
                 per worker, each holding a RangeWorker; restarts and retries by Ray
    job.py       run_batch: plan, skip what the manifest has, execute, merge per recording
                 (edge.log.merge), summary rows

Layout of OUTDIR: ``<recording>.mcap`` (merged, frames numbered 0 .. N-1 as a sequential
replay numbers them), ``manifest.json``, ``summary.csv``, ``parts/<recording>/<range>/``.
"""
