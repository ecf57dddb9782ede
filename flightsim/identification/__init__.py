"""Identification: closed-loop G(z) of an object's speed, heading and altitude loops.

``data`` samples step-test logs as the TCU sees them, ``oe`` fits one channel by
output error, ``model`` is the model-file format and its python-control objects,
``identify`` chooses orders and delays and writes model files, ``plan`` flies the
step tests of an identification plan.
"""
