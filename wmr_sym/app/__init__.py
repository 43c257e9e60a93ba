"""Layer 6, the application: the ``wmr-sym`` command line, the benchmark, the format
references of docs/ (``python -m wmr_sym.app.formats``), the animation, and the tool
module that reaches the symbolic derive package (``wmr-sym verify``)."""
