"""Identification of the BSR plant from logs: excitation plans (`excite`), log reading and
checks (`logs`), the output-error fit (`fit`), the command's outputs (`identify`) and the
check against secret plants (`evaluate`).  See docs/identify.md."""
