"""Evaluation and benchmarking: metrics, benchmark protocols, the evaluation loop, latency, reports.

- :mod:`las2.eval.metrics`: ``epe``, ``bad``, ``d1`` (numpy or torch inputs, bad-X and D1 in percent).
- :mod:`las2.eval.protocol`: per-benchmark pixel masks, headline metrics and aggregation (pooled / per image).
- :mod:`las2.eval.runner`: ``evaluate(matcher, dataset, protocol)`` for any object with ``predict(left, right)``.
- :mod:`las2.eval.sparsification`: sparsification / oracle / random curves of a confidence map and their AUC.
- :mod:`las2.eval.confidence`: the per-image and mean confidence figures of ``las2 eval --confidence``.
- :mod:`las2.eval.benchmark_sets`: ``load_benchmark(name, root)`` over :mod:`las2.data.readers`.
- :mod:`las2.eval.matchers`: ``GroundTruthRangeSGBM`` (SGBM searching each image's ground-truth range).
- :mod:`las2.eval.result_files`, :mod:`las2.eval.visualize`: JSON / markdown / CSV, disparity and error images.
- :mod:`las2.eval.latency`: ``measure_latency(...)``, the protocol behind ``las2 bench``.
- :mod:`las2.eval.plot`: accuracy against latency (``las2 report``; needs matplotlib).

Nothing heavy is imported here; import the submodules you need.
"""
