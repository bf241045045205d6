"""mackopt: data-driven robust flow control in Python.

Stages (data flows one way): ``flow`` -> ``ident`` -> ``models/`` -> ``synthesis`` ->
``analysis``. The numeric LTI type between stages is python-control's ``StateSpace``.
"""

__version__ = "0.1.0"
