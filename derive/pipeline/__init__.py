"""The pipeline at the top of derive: the derivation -> claims report -> export chain, the
``python -m derive`` command (:mod:`derive.pipeline.main`), ``wmr-sym verify``
(:mod:`derive.pipeline.verify`), the content-addressed cache and the report tables.

May import every layer below it; nothing of derive imports it (but ``derive.__main__``).
"""
