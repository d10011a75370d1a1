;!knitout-2
;;Machine: SVR093
;;Gauge: 14
;;Carriers: 1 2 3 4 5 6 7 8 9 10
;;Yarn-3: 1-40 lightblue
;;Yarn-4: 1-75 white
;;Yarn-1: 1-40 red
;;Yarn-2: 1-40 white
;;Position: Center
; knitd: carrier 3 firm yarn, carrier 4 soft yarn, carrier 1 waste yarn, carrier 2 draw thread; wale w on needle f(w+2)
; start on f2..f17: waste section (carrier 1: alternate tucks, 10 rows), the garment carriers come in on it, draw thread (carrier 2)
inhook 1
x-stitch-number 70
tuck - f17 1
tuck - f15 1
tuck - f13 1
tuck - f11 1
tuck - f9 1
tuck - f7 1
tuck - f5 1
tuck - f3 1
miss - f1 1
tuck + f2 1
tuck + f4 1
tuck + f6 1
tuck + f8 1
tuck + f10 1
tuck + f12 1
tuck + f14 1
tuck + f16 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
releasehook 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
knit - f17 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
knit - f17 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
knit - f17 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
knit - f17 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
outhook 1
; carrier 3 comes in on the waste section, ready for its first pass (+)
inhook 3
x-stitch-number 61
knit - f17 3
knit - f16 3
knit - f15 3
knit - f14 3
knit - f13 3
knit - f12 3
knit - f11 3
knit - f10 3
knit - f9 3
knit - f8 3
knit - f7 3
knit - f6 3
knit - f5 3
knit - f4 3
knit - f3 3
knit - f2 3
releasehook 3
; carrier 4 comes in on the waste section, ready for its first pass (+)
inhook 4
x-stitch-number 55
knit - f17 4
knit - f16 4
knit - f15 4
knit - f14 4
knit - f13 4
knit - f12 4
knit - f11 4
knit - f10 4
knit - f9 4
knit - f8 4
knit - f7 4
knit - f6 4
knit - f5 4
knit - f4 4
knit - f3 4
knit - f2 4
releasehook 4
; draw thread (carrier 2)
inhook 2
x-stitch-number 70
knit - f17 2
knit - f16 2
knit - f15 2
knit - f14 2
knit - f13 2
knit - f12 2
knit - f11 2
knit - f10 2
knit - f9 2
knit - f8 2
knit - f7 2
knit - f6 2
knit - f5 2
knit - f4 2
knit - f3 2
knit - f2 2
releasehook 2
outhook 2
; the garment: its first course knits on the draw-thread loops
; course 0 (+ wales 0..=15, yarn region 0)
x-stitch-number 55
knit + f3 4
knit + f5 4
knit + f7 4
knit + f9 4
knit + f11 4
knit + f13 4
knit + f15 4
knit + f17 4
x-stitch-number 61
knit + f2 3
knit + f4 3
knit + f6 3
knit + f8 3
knit + f10 3
knit + f12 3
knit + f14 3
knit + f16 3
; course 1 (- wales 0..=15, yarn region 0)
x-stitch-number 55
knit - f16 4
knit - f14 4
knit - f12 4
knit - f10 4
knit - f8 4
knit - f6 4
knit - f4 4
knit - f2 4
miss + f18 3
x-stitch-number 61
knit - f17 3
knit - f15 3
knit - f13 3
knit - f11 3
knit - f9 3
knit - f7 3
knit - f5 3
knit - f3 3
; course 2 (+ wales 0..=15, yarn region 0)
x-stitch-number 55
knit + f3 4
knit + f5 4
knit + f7 4
knit + f9 4
knit + f11 4
knit + f13 4
knit + f15 4
knit + f17 4
miss - f1 3
x-stitch-number 61
knit + f2 3
knit + f4 3
knit + f6 3
knit + f8 3
knit + f10 3
knit + f12 3
knit + f14 3
knit + f16 3
; course 3 (- wales 0..=15, yarn region 0)
x-stitch-number 55
knit - f16 4
knit - f14 4
knit - f12 4
knit - f10 4
knit - f8 4
knit - f6 4
knit - f4 4
knit - f2 4
miss + f18 3
x-stitch-number 61
knit - f17 3
knit - f15 3
knit - f13 3
knit - f11 3
knit - f9 3
knit - f7 3
knit - f5 3
knit - f3 3
; course 4 (+ wales 0..=15, yarn region 0)
x-stitch-number 55
knit + f3 4
knit + f5 4
knit + f7 4
knit + f9 4
knit + f11 4
knit + f13 4
knit + f15 4
knit + f17 4
miss - f1 3
x-stitch-number 61
knit + f2 3
knit + f4 3
knit + f6 3
knit + f8 3
knit + f10 3
knit + f12 3
knit + f14 3
knit + f16 3
; course 5 (- wales 0..=15, yarn region 0)
x-stitch-number 55
knit - f16 4
knit - f14 4
knit - f12 4
knit - f10 4
knit - f8 4
knit - f6 4
knit - f4 4
knit - f2 4
miss + f18 3
x-stitch-number 61
knit - f17 3
knit - f15 3
knit - f13 3
knit - f11 3
knit - f9 3
knit - f7 3
knit - f5 3
knit - f3 3
; end: carriers out, waste rows, needles dropped
outhook 3
outhook 4
inhook 1
x-stitch-number 70
knit - f17 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
releasehook 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
knit - f17 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
knit - f17 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
knit - f17 1
knit - f16 1
knit - f15 1
knit - f14 1
knit - f13 1
knit - f12 1
knit - f11 1
knit - f10 1
knit - f9 1
knit - f8 1
knit - f7 1
knit - f6 1
knit - f5 1
knit - f4 1
knit - f3 1
knit - f2 1
knit + f2 1
knit + f3 1
knit + f4 1
knit + f5 1
knit + f6 1
knit + f7 1
knit + f8 1
knit + f9 1
knit + f10 1
knit + f11 1
knit + f12 1
knit + f13 1
knit + f14 1
knit + f15 1
knit + f16 1
knit + f17 1
outhook 1
drop f2
drop f3
drop f4
drop f5
drop f6
drop f7
drop f8
drop f9
drop f10
drop f11
drop f12
drop f13
drop f14
drop f15
drop f16
drop f17
