frame: map
radius: 0.04
reflectors:
- id: 0
  x: 5.83
  y: 1.89
- id: 1
  x: 7.9
  y: 0.94
- id: 2
  x: 11.86
  y: 1.41
- id: 3
  x: 11.06
  y: 4.94
- id: 4
  x: 10.21
  y: 7.91
- id: 5
  x: 8.54
  y: 9.51
- id: 6
  x: 5.81
  y: 8.64
- id: 7
  x: 3.75
  y: 6.98
- id: 8
  x: 5.39
  y: 2.99
