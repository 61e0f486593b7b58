"""Evaluation: what frozen embeddings know, measured with XGBoost under honest protocols, and the report.

``run.evaluate`` is the entry point; ``protocols`` makes the splits (and refuses leaky ones),
``classifier`` wraps XGBoost, ``metrics`` scores predictions, ``baselines`` builds the raw-kinematics
features, ``figures`` draws UMAP and loss curves, ``report`` writes Markdown, HTML and JSON, and
``paper`` holds the published numbers printed beside ours.
"""
