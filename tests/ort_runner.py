"""Run ONNX models on this process's CPU kernels; the body of tests/kernel_paths.py's runs.

    python ort_runner.py INPUTS.npz OUTPUTS.npz MODEL.onnx...

INPUTS.npz holds one (N, ...) float32 array per model, under the model's file name. Each model
runs frame by frame on one thread. OUTPUTS.npz gets the (N, K) outputs under the same names,
and, for a model with a stored self-check reference, its result as JSON under "<name>.selfcheck".
numpy and onnxruntime only (plus edgedrive.perception.selfcheck when PYTHONPATH has src/), so
it runs under an emulated ARM64 Python that has nothing else.
"""

import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import onnxruntime as ort


def main(inputs: str, outputs: str, models: list[str]) -> None:
    from edgedrive.perception.selfcheck import check_session, run_frames

    res: dict[str, np.ndarray] = {}
    with np.load(inputs, allow_pickle=False) as x:
        for m in models:
            so = ort.SessionOptions()
            so.intra_op_num_threads = 1
            so.inter_op_num_threads = 1
            so.log_severity_level = 3
            sess = ort.InferenceSession(m, so, providers=["CPUExecutionProvider"])
            name = Path(m).name
            res[name] = run_frames(sess, x[name])
            check = check_session(sess, name, on_fail="warn")
            if check is not None:
                res[name + ".selfcheck"] = np.array(json.dumps(asdict(check)))
    np.savez(outputs, **res)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
