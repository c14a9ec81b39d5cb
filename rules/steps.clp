;;; steps.clp - the step counter: counter resets, cadence plausibility, steps missed while GNSS
;;; shows walking (too little hip swing), and the step distance against the GNSS distance.
;;; The steps reading is the speed derived from the steps of this epoch; its sigma is in m/s.
;;; No rule here depends on an accepted past value (only on the previous count), so none can lock
;;; a user out: the next epoch is judged afresh.

(defglobal
  ?*steps-max-cadence-hz* = 4.0      ; nobody makes more steps per second
  ?*steps-moving-mps* = 1.0          ; GNSS speed that means "walking"
  ?*steps-moving-acc-m* = 5.0        ; only fixes at least this good tell that
  ?*steps-quantisation* = 0.41       ; steps: count quantisation, 1 sigma
  ?*steps-scale-sigma* = 0.10        ; step-length scale uncertainty
  ?*steps-k* = 3.29
  ?*steps-mismatch-min-m* = 1.0)     ; a smaller difference is never a mismatch (pre-test)

(defrule steps-counter-reset
  (epoch (steps yes) (steps-delta ?n&~nil&:(< ?n 0)))
  =>
  (assert (verdict (sensor steps) (verdict reject) (code STEPS_COUNTER_RESET) (rule steps-counter-reset)
                   (text (str-cat "The step counter went back by " (abs ?n) " steps (restarted?): "
                                  "this epoch's steps are not used.")))))

(defrule steps-cadence-implausible
  (epoch (steps yes) (dt ?dt) (steps-delta ?n) (cadence ?c&~nil&:(> ?c ?*steps-max-cadence-hz*)))
  =>
  (assert (verdict (sensor steps) (verdict reject) (code STEPS_CADENCE_IMPLAUSIBLE)
                   (rule steps-cadence-implausible)
                   (text (str-cat "The step counter counted " ?n " steps in " (f1 ?dt) " s, "
                                  (f1 ?c) " per second: more than a person can make; not used.")))))

(defrule steps-missed
  "no steps although a good GNSS fix shows walking: the counter misses steps (too little hip swing)"
  (declare (salience 50))
  ?s <- (situation (standstill yes))
  (epoch (steps yes) (steps-delta 0) (dt ?dt&:(> ?dt 0.0)))
  ;; the fix's tests come after the join (they run only in an epoch without steps); satellites
  ;; unknown (nil) or at least 4
  (gnss-fix (r ?r) (speed ?v) (acc ?a) (sats ?n))
  (test (and (neq ?v nil) (neq ?n 0 1 2 3) (>= ?v ?*steps-moving-mps*) (<= ?a ?*steps-moving-acc-m*)))
  =>
  (modify ?s (standstill no) (gait walking))
  (assert (verdict (sensor steps) (verdict reject) (code STEPS_MISSED) (rule steps-missed)
                   (text (str-cat "No steps were counted although " (receiver-name ?r) " shows you walking "
                                  "at " (f1 ?v) " m/s: the step counter misses steps (too little hip "
                                  "swing?), so it is not used and you are not taken as standing still.")))))

(defrule steps-gnss-distance
  "the distance of this epoch's steps against the distance from the fix accepted one epoch ago"
  (declare (salience -10))
  ;; the pre-tests on the fix: the difference beyond the minimum and beyond k times the GNSS part of
  ;; its sigma alone (implied by the full test below, and far cheaper)
  (gnss-fix (r ?r) (la-prev yes) (la-d ?dg) (rel-sigma ?rs)
            (steps-diff ?diff&~nil&:(> ?diff ?*steps-mismatch-min-m*)&:(> ?diff (* ?*steps-k* ?rs))))
  ;; the epoch's and the situation's tests after the joins too: they run only for such a fix
  (epoch (steps ?st) (dt ?dt) (steps-delta ?n) (step-length ?L) (steps-sigma ?ss) (step-d ?sd)
         (step-sigma ?sl))
  (test (and (eq ?st yes) (> ?dt 0.0) (neq ?n nil) (> ?n 0)))
  (situation (gnss-class ?gc))
  (test (and (or (eq ?gc very_good) (eq ?gc good))
             (> ?diff
                (* ?*steps-k* (sqrt (+ (* ?rs ?rs) (** (* ?*steps-quantisation* ?L) 2) (* ?n ?sl ?sl)
                                       (** (* ?*steps-scale-sigma* ?n ?L) 2)))))))
  (not (verdict (sensor gnss) (slot ?r) (verdict reject|downweight)))
  =>
  (bind ?ds (* ?n ?L))
  (assert (verdict (sensor steps) (verdict downweight) (sigma (* 3.0 ?ss)) (code STEPS_GNSS_MISMATCH)
                   (rule steps-gnss-distance)
                   (text (str-cat ?n " steps make " (f1 ?ds) " m, but " (receiver-name ?r) " moved "
                                  (f1 ?dg) " m: the step length does not fit; steps used with three "
                                  "times their uncertainty.")))))
