"""The bus: zenoh key expressions, the binary wire format and session helpers.

Only this package, :mod:`twin.tower`, :mod:`twin.record` and :mod:`twin.live` import
zenoh; the core libraries stay free of it.
"""
