# SafeMap with G-PVR and D-BEVC off: the MapTRLite path with view masking (baseline+maskaug), trained inside
# SafeMap so that it pairs with the SafeMap arms under the same protocol.
defaults:
  - safemap
  - _self_

gpvr:
  enabled: false
dbevc:
  enabled: false
