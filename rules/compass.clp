;;; compass.clp - the two compasses: field-strength anomalies, their mutual consistency after their
;;; learned mounting offsets (a magnetic disturbance shows as disagreement: compass A, the HMR 3000,
;;; reacts at once; compass B, the DRM III, late and low-pass filtered), each compass against the
;;; prediction's heading, and against the GNSS course when walking fast under good GNSS.
;;;
;;; The corrected heading of compass s is wrap(azimuth_s - offset_s), offset_s the filter's learned
;;; mounting offset (prediction off0 / off1). Tests use Baarda's k = 3.29 (alpha0 = 0.1 %) to reject
;;; and the two-sided 95 % value 1.960 to down-weight (a soft action: the reading stays in use with a
;;; larger sigma; on vienna-tg2 2.576 caught 50 % of the disturbed readings, 1.960 62 %, model (a)).
;;;
;;; None of these rules depends on what was accepted before (only on this epoch and the
;;; prediction), and the test against the prediction only down-weights, so no compass rule can lock
;;; a user out; a disturbed compass is used again as soon as the two agree.

(defglobal
  ?*compass-k-reject* = 3.29
  ?*compass-k-down* = 1.960            ; down-weighting is soft: the 95 % two-sided value
  ?*compass-field-nominal-ut* = 48.0   ; total field in central Europe (Vienna about 48 uT)
  ?*compass-field-tolerance-ut* = 10.0 ; a car or lamp post changes it by more
  ?*compass-field-min-ut* = (- ?*compass-field-nominal-ut* ?*compass-field-tolerance-ut*)
  ?*compass-field-max-ut* = (+ ?*compass-field-nominal-ut* ?*compass-field-tolerance-ut*)
  ?*compass-course-speed-mps* = 1.2    ; walking fast enough for a usable GNSS course
  ?*compass-course-speed-sigma-mps* = 0.15 ; course sigma = this / speed, rad
  ?*compass-course-min-rad* = 0.1571  ; 10 gon: a smaller difference is never an outlier (pre-test)
  ?*compass-follow-factor* = 1.5)      ; compass B while it follows a sudden change of compass A

;;; ---- field strength ----------------------------------------------------------------------------

(defrule compass-field-anomaly
  (compass-reading (s ?c) (field ?f&~nil&:(not (<= ?*compass-field-min-ut* ?f ?*compass-field-max-ut*))))
  =>
  (assert (verdict (sensor compass) (slot ?c) (verdict reject) (code COMPASS_FIELD_ANOMALY)
                   (rule compass-field-anomaly)
                   (text (str-cat (compass-name ?c) " measures a magnetic field of " (f1 ?f) " uT where "
                                  "about " (f1 ?*compass-field-nominal-ut*) " uT are expected: something "
                                  "magnetic is near (car, lamp post, keys); not used.")))))

;;; ---- the two compasses against each other -------------------------------------------------------

(deffunction compass-a-is-off (?z0 ?z1 ?m0 ?m1)
  "TRUE if compass A rather than B is the one that left the common heading"
  ;; with a prediction that one of them contradicts: the one further from its predicted reading
  (if (and (numberp ?z0) (numberp ?z1) (> (max ?z0 ?z1) ?*compass-k-down*)) then (return (> ?z0 ?z1)))
  ;; without: the HMR reacts at once, so the one that moved more since the last epoch
  (if (and (numberp ?m0) (numberp ?m1)) then (return (> ?m0 ?m1)))
  ;; nothing to go by: the fast HMR is the usual suspect
  TRUE)

;;; Both compasses sense the same field: a disturbance enters compass A fully and compass B through
;;; its low-pass, exactly as a real turn does. In an epoch of its own, a disagreement therefore says
;;; "a sudden change of heading or of the field", not which: no reading is rejected on the pair
;;; alone (a rejected control reading of model (b) loses a real turn). Compass A is rejected only
;;; when its own predicted reading contradicts it too (with model (a) that prediction comes from GNSS
;;; and the past; with model (b) it contains this reading's turn and never does), or by its field.

(defrule compass-pair-inconsistent
  (epoch (c-pair-diff ?diff) (c-pair-sigma ?sd) (c-pair-z ?z&~nil&:(> ?z ?*compass-k-down*)))
  ;; which reading is which is told after the join (a test of every reading's slot would run
  ;; every epoch)
  (compass-reading (s ?c0) (sigma ?s0) (e-pred ?e0) (z-pred ?z0) (moved ?m0))
  (test (eq ?c0 0))
  (compass-reading (s ?c1) (sigma ?s1) (z-pred ?z1) (moved ?m1))
  (test (eq ?c1 1))
  =>
  (bind ?a-off (compass-a-is-off ?z0 ?z1 ?m0 ?m1))
  (bind ?f (if (> ?z ?*compass-k-reject*) then 3.0 else 2.0))
  (bind ?what (str-cat "The two compasses disagree by " (f1 (gon (abs ?diff))) " gon after their "
                       "mounting offsets, more than their noise allows (" (f1 (gon (* ?*compass-k-down* ?sd)))
                       " gon)"))
  (if (and ?a-off (> ?z ?*compass-k-reject*) (numberp ?z0) (> ?z0 ?*compass-k-reject*)) then
    ;; compass A left both compass B and its own predicted reading (with model (a) the prediction
    ;; comes from GNSS and the past, not from this reading): A is disturbed, B may follow late
    (assert (verdict (sensor compass) (slot 0) (verdict reject) (code COMPASS_DISTURBED)
                     (rule compass-pair-inconsistent)
                     (text (str-cat ?what ", and " (compass-name 0) " is " (f1 (gon (abs ?e0))) " gon off "
                                    "what the filter predicts it reads: it is disturbed, not used."))))
    (assert (verdict (sensor compass) (slot 1) (verdict downweight) (sigma (* 2.0 ?s1))
                     (code COMPASS_PAIR_INCONSISTENT) (rule compass-pair-inconsistent)
                     (text (str-cat ?what ". " (compass-name 1) " reacts late to a disturbance and "
                                    "may be affected too: used with twice its uncertainty."))))
   else (if ?a-off then
    ;; compass A moved first: a turn, or the onset of a magnetic disturbance, which B follows late
    (assert (verdict (sensor compass) (slot 0) (verdict downweight) (sigma (* ?f ?s0))
                     (code COMPASS_PAIR_INCONSISTENT) (rule compass-pair-inconsistent)
                     (text (str-cat ?what ". " (compass-name 0) " reacts at once to a turn and to a magnetic "
                                    "disturbance alike, and moved first: used with " (f1 ?f) " times its "
                                    "uncertainty until the two agree again."))))
    (assert (verdict (sensor compass) (slot 1) (verdict downweight) (sigma (* 2.0 ?s1))
                     (code COMPASS_PAIR_INCONSISTENT) (rule compass-pair-inconsistent)
                     (text (str-cat ?what ". " (compass-name 1) " follows turns and disturbances late: "
                                    "used with twice its uncertainty."))))
   else
    ;; B is off: it lags behind a turn or still carries a disturbance A has already left
    (assert (verdict (sensor compass) (slot 1) (verdict downweight) (sigma (* 3.0 ?s1))
                     (code COMPASS_LAGGING) (rule compass-pair-inconsistent)
                     (text (str-cat ?what ". " (compass-name 1) " is the one off: it lags behind "
                                    "turns and lets go of disturbances late; used with three times "
                                    "its uncertainty.")))))))

;;; A sudden change of compass A's reading, beyond what its noise explains between two epochs, is
;;; a turn or the onset or end of a magnetic disturbance (half-sine biases of 15-60 gon over 2-8 s on
;;; vienna-tg2): in this epoch nothing inside the compasses tells them apart, so compass A is used
;;; with twice its uncertainty. Compass B gets less (compass-b-follows-a, below): with model (b) it
;;; is the only heading observation without GNSS.

(defrule compass-sudden-change
  (compass-reading (s 0) (sigma ?s0) (moved ?m&~nil&:(> ?m (* ?*compass-k-down* 1.4142 ?s0))))
  (situation (standstill no))
  =>
  (assert (verdict (sensor compass) (slot 0) (verdict downweight) (sigma (* 2.0 ?s0))
                   (code COMPASS_SUDDEN_CHANGE) (rule compass-sudden-change)
                   (text (str-cat (compass-name 0) " changed by " (f1 (gon ?m)) " gon since the last "
                                  "epoch, more than its noise explains: a turn or a magnetic disturbance; "
                                  "used with twice its uncertainty.")))))

;;; The same sudden change reaches compass B through its low-pass (2 s on vienna-tg2): in this epoch
;;; B has taken up only part of it and goes on moving for the next seconds, whether the change is a
;;; turn or the onset or end of a disturbance, which B then carries longer than A. So B is used with
;;; a slightly larger uncertainty too. On vienna-tg2 this raises the share of B's readings with a
;;; disturbance of 15 gon or more that are down-weighted from 44 to 70 % (model (b), seeds 1..20)
;;; and leaves every section's r.m.s. as it was or better, with both models, on seeds 1..20 and
;;; 1000..1099. Twice B's uncertainty made model (b) 0.01 m worse in the sections without GNSS (B is
;;; then its only heading observation), and down-weighting B on its own changes as well made it
;;; 0.01 m worse in the section with little GNSS.

(defrule compass-b-follows-a
  (compass-reading (s 0) (sigma ?s0) (moved ?m&~nil&:(> ?m (* ?*compass-k-down* 1.4142 ?s0))))
  (compass-reading (s ?c1) (sigma ?s1))
  (test (eq ?c1 1))
  (situation (standstill no))
  =>
  (assert (verdict (sensor compass) (slot 1) (verdict downweight) (sigma (* ?*compass-follow-factor* ?s1))
                   (code COMPASS_LAGGING) (rule compass-b-follows-a)
                   (text (str-cat (compass-name 0) " changed by " (f1 (gon ?m)) " gon since the last epoch; "
                                  (compass-name 1) " senses the same field through its low-pass and "
                                  "follows such a change late: used with " (f1 ?*compass-follow-factor*)
                                  " times its uncertainty.")))))

;;; ---- each compass against the prediction's heading (down-weight only) --------------------------

(defrule compass-innovation
  (compass-reading (s ?c) (sigma ?s) (e-pred ?e) (z-pred ?z&~nil&:(> ?z ?*compass-k-down*)))
  =>
  (bind ?f (max 2.0 (/ ?z ?*compass-k-down*)))
  (assert (verdict (sensor compass) (slot ?c) (verdict downweight) (sigma (* ?f ?s))
                   (code COMPASS_INNOVATION) (rule compass-innovation)
                   (text (str-cat (compass-name ?c) " is " (f1 (gon (abs ?e))) " gon off the predicted "
                                  "heading: used with a " (f1 ?f) " times larger uncertainty.")))))

;;; ---- against the GNSS course when walking fast under good GNSS ----------------------------------
;;; Runs after the GNSS rules (salience -10) so that a doubtful fix's course is not used.

(defrule compass-gnss-course
  (declare (salience -10))
  (compass-reading (s ?c) (sigma ?s) (off-sigma ?os) (course-r ?r&~nil)
                   (e-course ?e&:(> ?e ?*compass-course-min-rad*))
                   (course-speed ?v&~nil&:(>= ?v ?*compass-course-speed-mps*)))
  (situation (gnss-class ?gc))
  (test (and (or (eq ?gc very_good) (eq ?gc good))
             (> ?e (* ?*compass-k-reject* (sqrt (+ (* ?s ?s) (* ?os ?os) (** (/ ?*compass-course-speed-sigma-mps* ?v) 2)))))))
  (not (verdict (sensor gnss) (slot ?r) (verdict reject|downweight)))
  =>
  (assert (verdict (sensor compass) (slot ?c) (verdict downweight) (sigma (* 3.0 ?s))
                   (code COMPASS_GNSS_COURSE) (rule compass-gnss-course)
                   (text (str-cat (compass-name ?c) " is " (f1 (gon ?e)) " gon off the course of "
                                  (receiver-name ?r) " while you walk at " (f1 ?v) " m/s: used with "
                                  "three times its uncertainty.")))))
