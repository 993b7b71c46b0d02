"""File edges: reading G-code inputs (:mod:`~gcodemag.files.inputs`), refusing what is not G-code
text (:mod:`~gcodemag.files.refusals`), the read position a progress bar shows
(:mod:`~gcodemag.files.read_progress`) and writing outputs atomically (:mod:`~gcodemag.files.outputs`).
"""
