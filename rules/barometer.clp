;;; barometer.clp - the two barometers: readings outside the physical range, spikes against the
;;; last pressure, and the consistency of the two barometers' changes (their absolute pressures
;;; differ by calibration; only changes are compared).
;;; Heights: dh = dp / 0.12 hPa/m near the ground (the paper's building: 0.1148 hPa/m).
;;; The spike test compares with the last pressure the session saw (accepted or not), so a lasting
;;; change is rejected at most once; and a change both barometers see is never a spike.

(defglobal
  ?*baro-hpa-per-m* = 0.12
  ?*baro-max-vertical-mps* = 3.0     ; a fast lift
  ?*baro-gap-s* = 30.0               ; after a longer gap there is nothing to compare with
  ?*baro-k* = 3.29
  ?*baro-spike-min-hpa* = 0.3        ; a smaller change is never a spike (quick pre-test)
  ?*baro-spike-min-neg-hpa* = (- 0.0 ?*baro-spike-min-hpa*)
  ?*baro-pair-min-hpa* = 0.2         ; a smaller difference is never inconsistent (quick pre-test)
  ?*baro-min-hpa* = 300.0
  ?*baro-max-hpa* = 1100.0)

(deffunction baro-allowed-m (?dt ?sigma) "largest plausible height change in ?dt seconds"
  (+ (* ?*baro-max-vertical-mps* ?dt) (* ?*baro-k* (sqrt 2.0) ?sigma)))

(defrule baro-out-of-range-a
  (epoch (b0 yes) (b0-p ?p&:(not (<= ?*baro-min-hpa* ?p ?*baro-max-hpa*))))
  =>
  (assert (verdict (sensor pressure) (slot 0) (verdict reject) (code BARO_OUT_OF_RANGE)
                   (rule baro-out-of-range)
                   (text (str-cat (barometer-name 0) " reads " (f1 ?p) " hPa, which is not an air "
                                  "pressure on the ground: sensor fault, not used.")))))

(defrule baro-out-of-range-b
  (epoch (b1 yes) (b1-p ?p&:(not (<= ?*baro-min-hpa* ?p ?*baro-max-hpa*))))
  =>
  (assert (verdict (sensor pressure) (slot 1) (verdict reject) (code BARO_OUT_OF_RANGE)
                   (rule baro-out-of-range)
                   (text (str-cat (barometer-name 1) " reads " (f1 ?p) " hPa, which is not an air "
                                  "pressure on the ground: sensor fault, not used.")))))

(deffunction baro-spike-p (?c ?dt ?sigma) "TRUE if a change of ?c hPa in ?dt s is faster than a lift"
  (and (numberp ?c) (> (abs ?c) ?*baro-spike-min-hpa*)
       (> (/ (abs ?c) ?*baro-hpa-per-m*) (baro-allowed-m ?dt ?sigma))))

(deffunction baro-spike-verdict (?s ?c ?dt)
  (assert (verdict (sensor pressure) (slot ?s) (verdict reject) (code BARO_SPIKE) (rule baro-spike)
                   (text (str-cat (barometer-name ?s) " changed by " (f2 ?c) " hPa in " (f1 ?dt)
                                  " s, that is " (f1 (/ (abs ?c) ?*baro-hpa-per-m*)) " m of height: "
                                  "a spike (door, wind, touch), not used.")))))

;;; One rule per barometer, so that the usual epoch (both changes within the pre-test's bound) is
;;; dismissed by one test of each change before anything else is looked at.

(defrule baro-spike-a
  "barometer A changed faster than a lift, and barometer B (if it can tell) did not"
  (epoch (b0-sigma ?s0) (b0-change ?c0&~nil&:(not (<= ?*baro-spike-min-neg-hpa* ?c0 ?*baro-spike-min-hpa*)))
         (b1-sigma ?s1) (b1-change ?c1) (dt ?dt&:(> ?dt 0.0)&:(<= ?dt ?*baro-gap-s*)))
  (test (and (baro-spike-p ?c0 ?dt ?s0) (not (baro-spike-p ?c1 ?dt ?s1))))
  =>
  (baro-spike-verdict 0 ?c0 ?dt))

(defrule baro-spike-b
  "barometer B changed faster than a lift, and barometer A (if it can tell) did not"
  (epoch (b0-sigma ?s0) (b0-change ?c0)
         (b1-sigma ?s1) (b1-change ?c1&~nil&:(not (<= ?*baro-spike-min-neg-hpa* ?c1 ?*baro-spike-min-hpa*)))
         (dt ?dt&:(> ?dt 0.0)&:(<= ?dt ?*baro-gap-s*)))
  (test (and (baro-spike-p ?c1 ?dt ?s1) (not (baro-spike-p ?c0 ?dt ?s0))))
  =>
  (baro-spike-verdict 1 ?c1 ?dt))

(defrule baro-pair-inconsistent
  "the two barometers' changes since the last epoch disagree: down-weight the one that moved more"
  ;; the full test right after its pre-test, both before dt (which is nearly always in range)
  (epoch (b0-sigma ?s0) (b0-change ?d0&~nil)
         (b1-sigma ?s1)
         (b1-change ?d1&~nil&:(> (abs (- ?d0 ?d1)) ?*baro-pair-min-hpa*)
                    &:(> (/ (abs (- ?d0 ?d1)) ?*baro-hpa-per-m*)
                         (* ?*baro-k* (sqrt (* 2.0 (+ (* ?s0 ?s0) (* ?s1 ?s1)))))))
         (dt ?dt&:(> ?dt 0.0)&:(<= ?dt ?*baro-gap-s*)))
  =>
  (bind ?bad (if (> (abs ?d0) (abs ?d1)) then 0 else 1))
  (bind ?s (if (= ?bad 0) then ?s0 else ?s1))
  (assert (verdict (sensor pressure) (slot ?bad) (verdict downweight) (sigma (* 3.0 ?s))
                   (code BARO_PAIR_INCONSISTENT) (rule baro-pair-inconsistent)
                   (text (str-cat "The two barometers changed differently (" (f2 ?d0) " and " (f2 ?d1)
                                  " hPa, " (f1 (/ (abs (- ?d0 ?d1)) ?*baro-hpa-per-m*)) " m of height "
                                  "apart); " (barometer-name ?bad) " moved more: used with three times "
                                  "its uncertainty.")))))
