"""Evaluation and artefacts: the Table III protocol, plots (Figs. 5–7), USD recording, ONNX export."""
