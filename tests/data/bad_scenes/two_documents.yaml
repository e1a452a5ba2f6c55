spacing: 0.02
---
spacing: 0.03
