"""depthsvc package: the self-supervised depth model and the batched inference service.

Kept torch-free, so `oda up` can check a `--depth-backend` name without loading torch.
"""

BACKENDS = ("eager", "folded", "compile", "onnx", "onnx-int8")  # depthsvc/inference.py
