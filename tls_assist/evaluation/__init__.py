"""Detector evaluation (``tls-assist eval``): metrics, dataset reader, latency and size, tables.

The command's entry point is :func:`tls_assist.evaluation.cli.main`.
"""
