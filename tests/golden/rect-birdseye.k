;!knitout-2
;;Machine: SVR093
;;Gauge: 14
;;Carriers: 1 2 3 4 5 6 7 8 9 10
;;Yarn-3: 1-40 lightblue
;;Yarn-4: 1-75 white
;;Yarn-1: 1-40 red
;;Position: Center
; knitd: carrier 3 firm yarn, carrier 4 soft yarn; wale w on needle f(w+1)
; cast-on on f1..f16: alternate tucks, a knit row
inhook 3
tuck - f16 3
tuck - f14 3
tuck - f12 3
tuck - f10 3
tuck - f8 3
tuck - f6 3
tuck - f4 3
tuck - f2 3
tuck + f1 3
tuck + f3 3
tuck + f5 3
tuck + f7 3
tuck + f9 3
tuck + f11 3
tuck + f13 3
tuck + f15 3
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
knit - f1 3
releasehook 3
inhook 4
tuck - f16 4
tuck - f14 4
tuck - f12 4
tuck - f10 4
tuck - f8 4
tuck - f6 4
tuck - f4 4
tuck - f2 4
; course 0 (+ wales 0..=15, yarn region 0)
knit + f1 3
miss + f2 3
knit + f3 3
miss + f4 3
knit + f5 3
miss + f6 3
knit + f7 3
miss + f8 3
knit + f9 3
miss + f10 3
knit + f11 3
miss + f12 3
knit + f13 3
miss + f14 3
knit + f15 3
knit + f2 4
miss + f3 4
knit + f4 4
miss + f5 4
knit + f6 4
miss + f7 4
knit + f8 4
miss + f9 4
knit + f10 4
miss + f11 4
knit + f12 4
miss + f13 4
knit + f14 4
miss + f15 4
knit + f16 4
releasehook 4
; course 1 (- wales 0..=15, yarn region 0)
miss + f16 3
knit - f16 3
miss - f15 3
knit - f14 3
miss - f13 3
knit - f12 3
miss - f11 3
knit - f10 3
miss - f9 3
knit - f8 3
miss - f7 3
knit - f6 3
miss - f5 3
knit - f4 3
miss - f3 3
knit - f2 3
knit - f15 4
miss - f14 4
knit - f13 4
miss - f12 4
knit - f11 4
miss - f10 4
knit - f9 4
miss - f8 4
knit - f7 4
miss - f6 4
knit - f5 4
miss - f4 4
knit - f3 4
miss - f2 4
knit - f1 4
; course 2 (+ wales 0..=15, yarn region 0)
miss - f1 3
knit + f1 3
miss + f2 3
knit + f3 3
miss + f4 3
knit + f5 3
miss + f6 3
knit + f7 3
miss + f8 3
knit + f9 3
miss + f10 3
knit + f11 3
miss + f12 3
knit + f13 3
miss + f14 3
knit + f15 3
knit + f2 4
miss + f3 4
knit + f4 4
miss + f5 4
knit + f6 4
miss + f7 4
knit + f8 4
miss + f9 4
knit + f10 4
miss + f11 4
knit + f12 4
miss + f13 4
knit + f14 4
miss + f15 4
knit + f16 4
; course 3 (- wales 0..=15, yarn region 0)
miss + f16 3
knit - f16 3
miss - f15 3
knit - f14 3
miss - f13 3
knit - f12 3
miss - f11 3
knit - f10 3
miss - f9 3
knit - f8 3
miss - f7 3
knit - f6 3
miss - f5 3
knit - f4 3
miss - f3 3
knit - f2 3
knit - f15 4
miss - f14 4
knit - f13 4
miss - f12 4
knit - f11 4
miss - f10 4
knit - f9 4
miss - f8 4
knit - f7 4
miss - f6 4
knit - f5 4
miss - f4 4
knit - f3 4
miss - f2 4
knit - f1 4
; course 4 (+ wales 0..=15, yarn region 0)
miss - f1 3
knit + f1 3
miss + f2 3
knit + f3 3
miss + f4 3
knit + f5 3
miss + f6 3
knit + f7 3
miss + f8 3
knit + f9 3
miss + f10 3
knit + f11 3
miss + f12 3
knit + f13 3
miss + f14 3
knit + f15 3
knit + f2 4
miss + f3 4
knit + f4 4
miss + f5 4
knit + f6 4
miss + f7 4
knit + f8 4
miss + f9 4
knit + f10 4
miss + f11 4
knit + f12 4
miss + f13 4
knit + f14 4
miss + f15 4
knit + f16 4
; course 5 (- wales 0..=15, yarn region 0)
miss + f16 3
knit - f16 3
miss - f15 3
knit - f14 3
miss - f13 3
knit - f12 3
miss - f11 3
knit - f10 3
miss - f9 3
knit - f8 3
miss - f7 3
knit - f6 3
miss - f5 3
knit - f4 3
miss - f3 3
knit - f2 3
knit - f15 4
miss - f14 4
knit - f13 4
miss - f12 4
knit - f11 4
miss - f10 4
knit - f9 4
miss - f8 4
knit - f7 4
miss - f6 4
knit - f5 4
miss - f4 4
knit - f3 4
miss - f2 4
knit - f1 4
; end: carriers out, waste rows, needles dropped
outhook 3
outhook 4
inhook 1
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
knit - f1 1
releasehook 1
knit + f1 1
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
knit - f1 1
knit + f1 1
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
knit - f1 1
knit + f1 1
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
knit - f1 1
knit + f1 1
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
outhook 1
drop f1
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
